"""Rigid registration recovers known motions of an asymmetric object, with noise and crops."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from support.meshes import toy_truck

from subscene.evaluation.register import RegisterOptions, apply_transform, register


def _motion(rng: np.random.Generator, angle_deg: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    t = np.eye(4)
    t[:3, :3] = Rotation.from_rotvec(np.deg2rad(angle_deg) * axis).as_matrix()
    t[:3, 3] = rng.uniform(-200, 200, 3)
    return t


def _errors(est: np.ndarray, true: np.ndarray, extent: float) -> tuple[float, float]:
    dr = est[:3, :3] @ true[:3, :3].T
    ang = float(np.arccos(np.clip((np.trace(dr) - 1) / 2, -1, 1)))
    # compare where the transforms send the object, relative to its size
    probe = np.array([[0, 0, 0], [35, 15, 30], [-35, -15, 0]], float)
    dt = np.abs(apply_transform(probe, est) - apply_transform(probe, true)).max() / extent
    return ang, float(dt)


@pytest.mark.parametrize("angle,seed", [(120, 1), (180, 2)])
def test_recovers_known_motion(angle: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    ref = toy_truck(20000, rng)
    true = _motion(rng, angle)
    # source = the reference seen through the inverse motion, resampled, so that
    # register(source, ref) must return `true`
    src = apply_transform(toy_truck(15000, rng), np.linalg.inv(true))
    reg = register(src, ref)
    assert reg.status == "ok", reg.reason
    ang, dt = _errors(reg.transform, true, 80.0)
    assert ang < 1e-3 and dt < 1e-3, (reg.hypothesis, ang, dt)
    assert reg.fitness > 0.95 and reg.rmse < 0.5


def test_exact_subset_is_recovered_precisely() -> None:
    rng = np.random.default_rng(7)
    ref = toy_truck(15000, rng)
    true = _motion(rng, 150)
    src = apply_transform(ref[rng.choice(len(ref), 8000, replace=False)], np.linalg.inv(true))
    reg = register(src, ref)
    ang, dt = _errors(reg.transform, true, 80.0)
    assert ang < 1e-4 and dt < 1e-4


def test_noise_and_partial_overlap() -> None:
    rng = np.random.default_rng(3)
    ref = toy_truck(20000, rng)
    part = toy_truck(20000, rng)
    part = part[part[:, 0] > -10]  # only the front ~2/3 of the truck was reconstructed
    part = part + rng.normal(0, 0.3, part.shape)
    true = _motion(rng, 100)
    reg = register(apply_transform(part, np.linalg.inv(true)), ref)
    assert reg.status == "ok", reg.reason
    ang, dt = _errors(reg.transform, true, 80.0)
    assert ang < 1e-3 and dt < 1e-3
    assert reg.coverage < 0.9 < reg.fitness  # partial: most of it fits, it covers part


def test_unrelated_cloud_is_na_and_tiny_cloud_is_na() -> None:
    rng = np.random.default_rng(4)
    ref = toy_truck(5000, rng)
    blob = rng.normal(0, 300, (5000, 3))
    reg = register(blob, ref, RegisterOptions(min_fitness=0.3))
    assert reg.status == "NA" and "registration failed" in reg.reason
    reg = register(ref[:5], ref)
    assert reg.status == "NA" and "5 points" in reg.reason
    d = reg.to_dict()
    assert d["transform"] == np.eye(4).tolist()


def test_scale_refinement() -> None:
    rng = np.random.default_rng(5)
    ref = toy_truck(15000, rng)
    true = _motion(rng, 40)
    src = apply_transform(ref, np.linalg.inv(true)) * 1.02
    reg = register(src, ref, RegisterOptions(with_scale=True))
    assert reg.scale == pytest.approx(1 / 1.02, rel=2e-3)


def test_refinement_ignores_cloud_points_far_from_the_reference(caplog) -> None:
    """A raw cloud holds the whole room around the object: the refinement runs on the
    points near the reference only, and still lands the object on it."""
    rng = np.random.default_rng(6)
    ref = toy_truck(15000, rng)
    true = _motion(rng, 30)
    room = rng.uniform(-3000, 3000, (60000, 3))
    room = room[np.abs(room).max(1) > 400]  # nothing of the room within 0.4 m of the truck
    src = apply_transform(np.vstack([toy_truck(15000, rng), room]), np.linalg.inv(true))
    # start near the answer, as from a reference already registered to the mesh
    start = true.copy()
    start[:3, 3] += 2.0
    with caplog.at_level("INFO", logger="subscene.evaluation.register"):
        reg = register(src, ref, init=start)
    assert f"refining on the 15000 of {len(src)} cloud points" in caplog.text
    assert reg.status == "ok" and reg.coverage > 0.95 and reg.fitness < 0.3
    ang, dt = _errors(reg.transform, true, 80.0)
    assert ang < 1e-3 and dt < 1e-3
