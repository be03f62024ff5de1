"""`subscene evaluate`: registration + C2C metrics JSON, NA on failure, ground-truth mesh."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from support.meshes import toy_truck, toy_truck_mesh

from subscene.cli import main
from subscene.core.plyio import read_ply, write_ply
from subscene.evaluation.evaluate import EVAL_KEYS, EvaluateOptions, evaluate_cloud
from subscene.evaluation.register import apply_transform


def _moved(xyz: np.ndarray, seed: int) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("zyx", [100, 20, -30], degrees=True).as_matrix()
    t[:3, 3] = [40, -300, 12]
    return apply_transform(xyz, t)


def test_registered_metrics(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    ref = toy_truck(20000, rng)
    sigma = 0.2
    cloud = toy_truck(10000, rng)
    # noise along z only: faces with z normals carry it, others are unaffected
    cloud[:, 2] += rng.normal(0, sigma, len(cloud))
    write_ply(tmp_path / "ref.ply", ref)
    write_ply(tmp_path / "cloud.ply", _moved(cloud, 1), np.full((len(cloud), 3), 200, np.uint8))
    out = evaluate_cloud(
        tmp_path / "cloud.ply", tmp_path / "ref.ply", tmp_path / "m.json",
        EvaluateOptions(aligned_out=tmp_path / "aligned.ply", distances_out=tmp_path / "d.csv"),
    )
    m = json.loads(out.read_text())
    assert m["status"] == "ok" and m["units"] == "mm"
    assert m["n_points"] == 10000 and m["n_reference"] == 20000 and m["o2s"] == pytest.approx(2.0)
    assert m["model"] == "ls" and m["k"] == 12
    assert 0 < m["mean"] < 0.2 and m["sd"] < 0.2 and m["median"] <= m["p95"] <= m["max"]
    assert m["near_dist"] == 1.0 and m["near_fraction"] > 0.99 and m["coverage_fraction"] > 0.95
    assert len(m["registration"]["transform"]) == 4 and m["registration"]["fitness"] > 0.9
    aligned, rgb = read_ply(tmp_path / "aligned.ply")
    assert len(aligned) == 10000 and rgb is not None and (rgb == 200).all()
    assert np.abs(aligned - cloud).max() < 1.5  # back in the reference frame
    d = np.loadtxt(tmp_path / "d.csv", delimiter=",", skiprows=1)
    assert d.shape == (10000, 4) and d[:, 3].mean() == pytest.approx(m["mean"], abs=1e-5)


def test_a_cloud_half_off_the_object_says_so_beside_ok(tmp_path: Path) -> None:
    """The consistency figures: a registered cloud with half its points smeared off the
    surface is still ok, but near_fraction says only half of it lies on the reference."""
    rng = np.random.default_rng(4)
    ref = toy_truck(20000, rng)
    on = toy_truck(5000, rng)
    smear = on + rng.normal(0, 6.0, on.shape)
    write_ply(tmp_path / "ref.ply", ref)
    write_ply(tmp_path / "good.ply", on)
    write_ply(tmp_path / "smeared.ply", np.concatenate([on, smear]))
    for name in ("good", "smeared"):
        main(["evaluate", str(tmp_path / f"{name}.ply"), "--reference", str(tmp_path / "ref.ply"),
              "--out", str(tmp_path / f"{name}.json"), "--no-register"])
    good = json.loads((tmp_path / "good.json").read_text())
    smeared = json.loads((tmp_path / "smeared.json").read_text())
    assert good["status"] == smeared["status"] == "ok"
    assert good["near_fraction"] > 0.99 and 0.5 < smeared["near_fraction"] < 0.65


def test_identical_cloud_without_registration_is_zero(tmp_path: Path) -> None:
    ref = toy_truck(3000, np.random.default_rng(1))
    write_ply(tmp_path / "ref.ply", ref)
    for model in ("none", "ls", "quadric"):
        rc = main(["evaluate", str(tmp_path / "ref.ply"), "--reference", str(tmp_path / "ref.ply"),
                   "--out", str(tmp_path / f"{model}.json"), "--no-register", "--model", model])
        m = json.loads((tmp_path / f"{model}.json").read_text())
        assert rc == 0 and m["status"] == "ok" and m["mean"] == 0 and m["sd"] == 0


def test_failed_registration_is_na_with_exit_zero(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    write_ply(tmp_path / "ref.ply", toy_truck(4000, rng))
    write_ply(tmp_path / "blob.ply", rng.normal(0, 500, (3000, 3)))
    rc = main(["evaluate", str(tmp_path / "blob.ply"), "--reference", str(tmp_path / "ref.ply"),
               "--out", str(tmp_path / "m.json"), "--min-fitness", "0.3",
               "--aligned-out", str(tmp_path / "a.ply")])
    m = json.loads((tmp_path / "m.json").read_text())  # strict JSON: NaN would not parse
    assert rc == 0 and m["status"] == "NA" and "registration failed" in m["reason"]
    assert m["n_points"] == 3000 and m["mean"] is None and not (tmp_path / "a.ply").exists()
    write_ply(tmp_path / "empty.ply", np.zeros((0, 3)))
    evaluate_cloud(tmp_path / "empty.ply", tmp_path / "ref.ply", tmp_path / "e.json")
    e = json.loads((tmp_path / "e.json").read_text())
    assert e["status"] == "NA" and e["reason"] == "cloud is empty" and e["o2s"] is None


def test_missing_reference_is_a_user_error(tmp_path: Path, capsys) -> None:
    write_ply(tmp_path / "c.ply", np.zeros((10, 3)))
    rc = main(["evaluate", str(tmp_path / "c.ply"), "--reference", str(tmp_path / "nope.ply"),
               "--out", str(tmp_path / "m.json")])
    assert rc == 2 and "nope.ply" in capsys.readouterr().err


def _truck_mesh(path: Path, shift: float = 0.0) -> Path:
    """toy_truck's true surface as a triangle mesh (moved along x by ``shift``)."""
    import open3d as o3d

    verts, faces = toy_truck_mesh(shift)
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(verts),
                                     o3d.utility.Vector3iVector(faces))
    o3d.io.write_triangle_mesh(str(path), mesh)
    return path


def test_ground_truth_mesh(tmp_path: Path) -> None:
    _truck_mesh(tmp_path / "gt.ply")
    rng = np.random.default_rng(3)
    cloud = toy_truck(6000, rng)
    write_ply(tmp_path / "ref.ply", toy_truck(8000, rng))
    write_ply(tmp_path / "cloud.ply", _moved(cloud, 2))
    out = evaluate_cloud(tmp_path / "cloud.ply", tmp_path / "ref.ply", tmp_path / "m.json",
                         EvaluateOptions(mesh_samples=15000), mesh=tmp_path / "gt.ply")
    m = json.loads(out.read_text())
    assert m["status_gt"] == "ok" and m["mean_gt"] < 0.05 and m["sd_gt"] < 0.05
    # every key of the contract, always, in its order
    assert tuple(m) == EVAL_KEYS
    section = (Path(__file__).parents[1] / "docs" / "contracts.md").read_text().split(
        "### eval.json")[1].split("###")[0]
    for key in m:
        assert f"`{key}`" in section, f"eval.json key {key} is not in docs/contracts.md"


def test_options_come_from_one_place(tmp_path: Path, capsys) -> None:
    """evaluate's help shows the C2C and registration defaults of their own dataclasses."""
    from subscene.evaluation.c2c import C2COptions
    from subscene.evaluation.register import RegisterOptions

    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"(default: {C2COptions().k})" in text and "--threads" in text
    assert f"(default: {RegisterOptions().min_fitness})" in text
    write_ply(tmp_path / "c.ply", np.zeros((10, 3)))
    rc = main(["evaluate", str(tmp_path / "c.ply"), "--reference", str(tmp_path / "c.ply"),
               "--out", str(tmp_path / "m.json"), "--min-fitness", "2"])
    assert rc == 2 and "min_fitness" in capsys.readouterr().err


def test_reference_measured_against_its_mesh_starts_each_cloud(tmp_path: Path) -> None:
    """`reference --mesh` measures the reference against the truth (the reference-vs-mesh
    row) and keeps its transform; a cloud evaluated with that report reaches the mesh through
    its reference with one ICP, landing where the full search lands. A report made against
    another mesh file is not trusted."""
    mesh = _truck_mesh(tmp_path / "gt.ply")
    rng = np.random.default_rng(5)
    ref = _moved(toy_truck(8000, rng), 3)  # the reference's own frame is not the mesh's
    ref[:, 2] += rng.normal(0, 0.1, len(ref))
    write_ply(tmp_path / "ref.ply", ref)
    assert main(["reference", str(tmp_path / "ref.ply"), "--out", str(tmp_path / "clean.ply"),
                 "--report", str(tmp_path / "clean.json"), "--mesh", str(mesh), "--no-plane",
                 "--sor-neighbors", "0", "--no-cluster"]) == 0
    clean = json.loads((tmp_path / "clean.json").read_text())
    assert clean["status_gt"] == "ok" and 0 < clean["mean_gt"] < 0.15
    assert clean["mesh"] == str(mesh) and "n_valid_gt" in clean

    write_ply(tmp_path / "cloud.ply", _moved(toy_truck(6000, rng), 2))
    runs = {"full": [], "through": ["--reference-report", str(tmp_path / "clean.json")]}
    other = _truck_mesh(tmp_path / "other.ply", shift=0.001)
    for name, extra in (*runs.items(), ("other", ["--reference-report", str(tmp_path / "clean.json")])):
        m = other if name == "other" else mesh
        main(["evaluate", str(tmp_path / "cloud.ply"), "--reference", str(tmp_path / "clean.ply"),
              "--out", str(tmp_path / f"{name}.json"), "--mesh", str(m), *extra])
    full, through, against_other = (json.loads((tmp_path / f"{n}.json").read_text())
                                    for n in ("full", "through", "other"))
    assert through["registration_gt"]["hypothesis"] == "given"
    assert full["registration_gt"]["hypothesis"] != "given"
    assert against_other["registration_gt"]["hypothesis"] != "given"
    assert through["status_gt"] == full["status_gt"] == "ok"
    assert through["mean_gt"] == pytest.approx(full["mean_gt"], abs=0.01) and full["mean_gt"] < 0.05
