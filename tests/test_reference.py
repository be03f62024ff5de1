"""Reference cleaning (turntable, background, outliers, far cluster) and object dimensions."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_register import toy_truck

from subscene.cli import main
from subscene.core.plyio import read_ply, write_ply
from subscene.evaluation.dimensions import dimensions, oriented_box_dimensions
from subscene.evaluation.reference import ReferenceOptions, clean_arrays


def _scene(rng: np.random.Generator):
    obj = toy_truck(30000, rng)
    obj = obj[obj[:, 2] > 1.0]  # a reconstruction never sees the underside
    a = rng.uniform(0, 2 * np.pi, 15000)
    r = 80 * np.sqrt(rng.uniform(0, 1, 15000))
    disc = np.column_stack([r * np.cos(a), r * np.sin(a), rng.normal(0, 0.1, 15000)])
    base = np.column_stack([rng.uniform(-40, 40, (1500, 2)), rng.uniform(-25, -5, 1500)])
    scattered = rng.uniform(-200, 200, (1000, 3))
    far = rng.normal([300, 0, 50], 8, (3000, 3))
    rest = np.concatenate([disc, base, scattered, far])
    pts = np.concatenate([obj, rest])
    is_obj = np.r_[np.ones(len(obj), bool), np.zeros(len(rest), bool)]
    return pts, is_obj


def _rigid(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rot = Rotation.from_euler("zyx", [33, 70, -20], degrees=True).as_matrix()
    return rot, np.array([5.0, -40, 300]) * seed


def test_cleaning_keeps_object_and_drops_the_rest() -> None:
    rng = np.random.default_rng(0)
    pts, is_obj = _scene(rng)
    rot, t = _rigid(1)
    moved = pts @ rot.T + t
    keep, rep = clean_arrays(moved)
    assert keep[is_obj].mean() >= 0.95
    assert keep[~is_obj].mean() < 0.02
    assert rep["n_input"] == len(pts) and rep["n_output"] == keep.sum()
    counts = [rep[k] for k in ("n_input", "n_after_plane", "n_after_footprint",
                               "n_after_outliers", "n_after_cluster", "n_output")]
    assert counts == sorted(counts, reverse=True)
    np.testing.assert_allclose(rep["up"], rot @ [0, 0, 1], atol=1e-2)
    d = rep["dimensions"]
    assert d["length"] == pytest.approx(72, abs=1.5) and d["width"] == pytest.approx(32, abs=1.5)
    assert d["height"] == pytest.approx(31, abs=1.5)


def test_cameras_decide_up_and_cli(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    pts, is_obj = _scene(rng)
    write_ply(tmp_path / "ctrl.ply", pts, np.full((len(pts), 3), 9, np.uint8))
    a = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    cams = np.column_stack([300 * np.cos(a), 300 * np.sin(a), np.full(12, 150.0)])
    rows = "\n".join(f"{i:06d}.jpg,{x},{y},{z}" for i, (x, y, z) in enumerate(cams / 10))
    (tmp_path / "cameras.csv").write_text("image,cx_world,cy_world,cz_world\n" + rows + "\n")
    rc = main(["reference", str(tmp_path / "ctrl.ply"), "--out", str(tmp_path / "ref.ply"),
               "--report", str(tmp_path / "clean.json"), "--cameras", str(tmp_path / "cameras.csv"),
               "--camera-scale", "10"])
    rep = json.loads((tmp_path / "clean.json").read_text())
    xyz, rgb = read_ply(tmp_path / "ref.ply")
    assert rc == 0 and rep["status"] == "ok" and rep["up_from"] == "cameras"
    assert len(xyz) == rep["n_output"] and rgb is not None
    assert rep["up"][2] > 0.99
    # no turntable in the cloud: the truck's flat top is the dominant plane, but the object
    # lies below it, away from the cameras, so it is not taken for the turntable
    truck = pts[is_obj]
    keep, rep2 = clean_arrays(truck, ReferenceOptions(), camera_centres=cams)
    assert "no turntable" in rep2["plane_note"] and keep.mean() > 0.97
    assert rep2["up_from"] == "camera orbit axis" and rep2["up"][2] > 0.99
    assert rep2["dimensions"]["height"] == pytest.approx(31, abs=1.5)


def test_scale_report_scales_the_camera_centres(tmp_path: Path) -> None:
    """--scale-report reads the factor itself (the workflow parses no JSON)."""
    rng = np.random.default_rng(1)
    pts, _ = _scene(rng)
    write_ply(tmp_path / "ctrl.ply", pts)
    a = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    cams = np.column_stack([300 * np.cos(a), 300 * np.sin(a), np.full(12, 150.0)])
    rows = "\n".join(f"{i:06d}.jpg,{x},{y},{z}" for i, (x, y, z) in enumerate(cams / 10))
    (tmp_path / "cameras.csv").write_text("image,cx_world,cy_world,cz_world\n" + rows + "\n")
    base = ["reference", str(tmp_path / "ctrl.ply"), "--out", str(tmp_path / "ref.ply"),
            "--cameras", str(tmp_path / "cameras.csv")]
    (tmp_path / "scale.json").write_text(json.dumps({"status": "ok", "scale_factor": 10.0}))
    assert main([*base, "--report", str(tmp_path / "a.json"),
                 "--scale-report", str(tmp_path / "scale.json")]) == 0
    assert main([*base, "--report", str(tmp_path / "b.json"), "--camera-scale", "10"]) == 0
    by_report = json.loads((tmp_path / "a.json").read_text())
    by_factor = json.loads((tmp_path / "b.json").read_text())
    assert by_report["camera_scale"] == 10.0 and by_report["up_from"] == "cameras"
    assert by_report["n_output"] == by_factor["n_output"]
    # an NA scale: the cameras are left out, the cleaning still runs
    (tmp_path / "na.json").write_text(json.dumps({"status": "NA", "scale_factor": None}))
    assert main([*base, "--report", str(tmp_path / "c.json"),
                 "--scale-report", str(tmp_path / "na.json")]) == 0
    assert json.loads((tmp_path / "c.json").read_text())["camera_scale"] is None
    (tmp_path / "bad.json").write_text(json.dumps({"status": "ok", "scale_factor": -67.0}))
    assert main([*base, "--report", str(tmp_path / "d.json"),
                 "--scale-report", str(tmp_path / "bad.json")]) == 2


def _box_points(size, n, rng):
    lo, hi = -np.asarray(size) / 2, np.asarray(size) / 2
    pts = rng.uniform(lo, hi, (n, 3))
    face = rng.integers(0, 3, n)
    side = rng.integers(0, 2, n)
    pts[np.arange(n), face] = np.where(side == 1, hi[face], lo[face])
    return pts + [0, 0, size[2] / 2]


def test_dimensions_of_rotated_box_with_strays() -> None:
    rng = np.random.default_rng(2)
    box = _box_points((71, 31, 26), 30000, rng)
    spin = Rotation.from_euler("z", 37, degrees=True).as_matrix()
    tilt = Rotation.from_euler("xy", [50, -20], degrees=True).as_matrix()
    pts = box @ spin.T @ tilt.T + [10, 20, 30]
    pts = np.concatenate([pts, rng.uniform(-300, 300, (60, 3))])  # 0.2 % strays
    d = dimensions(pts, up=tilt @ [0, 0, 1])
    assert d["length"] == pytest.approx(71, abs=0.5)
    assert d["width"] == pytest.approx(31, abs=0.5)
    assert d["height"] == pytest.approx(26, abs=0.5)
    flat = _box_points((91, 93, 27), 30000, rng) @ tilt.T
    d = dimensions(flat)  # up unknown: the smallest-variance axis
    assert d["up_from"] == "smallest-variance axis"
    assert (d["length"], d["width"], d["height"]) == pytest.approx((93, 91, 27), abs=0.6)
    o = oriented_box_dimensions(box @ spin.T @ tilt.T)
    assert (o["length"], o["width"], o["height"]) == pytest.approx((71, 31, 26), abs=0.3)


def test_dimensions_of_a_cross_with_a_thin_fin() -> None:
    """An airplane's footprint is a cross: the minimum-area rectangle lies diagonally and
    measured 79 x 77 mm of 91 x 93; fixed percentiles cut the tail fin (22 of 27 mm high)."""
    rng = np.random.default_rng(5)
    fuselage = _box_points((91, 12, 10), 30000, rng)
    wings = _box_points((16, 93, 2), 30000, rng) + [5, 0, 4]
    fin = _box_points((8, 1.5, 17), 1500, rng) + [-40, 0, 10]
    plane = np.concatenate([fuselage, wings, fin])
    for angle in (0, 30, 71):
        spin = Rotation.from_euler("z", angle, degrees=True).as_matrix()
        d = dimensions(plane @ spin.T, up=np.array([0, 0, 1.0]))
        assert (d["length"], d["width"], d["height"]) == pytest.approx((93, 91, 27), abs=0.6)
