"""Scale from measured pairs: a synthetic COLMAP model with a known similarity to millimetres."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from scipy.spatial.transform import Rotation

from subscene.cli import main
from subscene.core.errors import ConfigError, InputError
from subscene.core.plyio import read_ply, write_ply
from subscene.reconstruction.scale import (
    PairResult,
    ScaleOptions,
    ScaleReport,
    compute_scale,
    scale_cameras,
    scale_cloud,
)

A = 0.037  # SfM units per mm
R_S = Rotation.from_euler("xyz", [20, -35, 70], degrees=True).as_matrix()
T_S = np.array([1.5, -0.3, 2.0])

PAIRS = {  # name -> (p1, p2) on a truck-sized object, mm, object frame
    "length": ([-35.0, 0.0, 10.0], [36.0, 0.0, 10.0]),
    "width": ([10.0, -15.5, 12.0], [10.0, 15.5, 12.0]),
    "height": ([0.0, 14.0, 0.0], [0.0, 14.0, 26.0]),
    "hidden": ([0.0, 0.0, 0.0], [5.0, 0.0, 0.0]),
}


def _orbit(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Cameras (R, t) in mm looking at the origin from a tilted circle, OpenCV axes."""
    out = []
    for a in np.linspace(0, 2 * np.pi, n, endpoint=False):
        c = np.array([300 * np.cos(a), 300 * np.sin(a), 120.0])
        z = -c / np.linalg.norm(c)
        x = np.cross(z, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        r = np.stack([x, y, z])
        out.append((r, -r @ c))
    return out


def build_scene(tmp: Path, n_views: int = 12, noise_px: float = 0.0, bad_click: bool = False):
    cam = pycolmap.Camera.create_from_model_name(1, "SIMPLE_RADIAL", 900.0, 1280, 720)
    cam.params = [900.0, 640.5, 360.5, -0.08]
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(cam)
    rng = np.random.default_rng(0)
    poses = _orbit(n_views)
    pairs = []
    for name, (p1, p2) in PAIRS.items():
        obs = []
        for f, (r, t) in enumerate(poses, start=1):
            if name == "hidden" and f > 1:
                break
            uv = [cam.img_from_cam(r @ np.array(p) + t) - 0.5 + rng.normal(0, noise_px, 2)
                  for p in (p1, p2)]
            if bad_click and name == "length" and f == 3:
                uv[0] = uv[0] + [60.0, -40.0]
            obs.append({"frame": f, "p1_px": uv[0].tolist(), "p2_px": uv[1].tolist()})
        obs.append({"frame": 999, "p1_px": [1, 2], "p2_px": [3, 4]})  # frame not registered
        d = float(np.linalg.norm(np.subtract(p2, p1)))
        pairs.append({"name": name, "object_id": 1, "p1": p1, "p2": p2, "distance_mm": d,
                      "observations": obs})
    pairs.append({"name": "other", "object_id": 2, "distance_mm": 10.0, "observations": []})
    for f, (r, t) in enumerate(poses, start=1):
        # SfM frame: X_sfm = A R_S X_mm + T_S  =>  cam_from_world_sfm = [r R_S^T | A t - r R_S^T T_S]
        rs = r @ R_S.T
        ts = A * t - rs @ T_S
        img = pycolmap.Image(name=f"{f:06d}.jpg", camera_id=1, image_id=f)
        rec.add_image_with_trivial_frame(img, pycolmap.Rigid3d(np.column_stack([rs, ts])))
    sparse = tmp / "sparse"
    sparse.mkdir(parents=True)
    rec.write(str(sparse))
    meas = tmp / "measurements.json"
    meas.write_text(json.dumps({"units": "mm", "pairs": pairs}))
    return sparse, meas


def test_recovers_known_factor_and_skips_hidden_pair(tmp_path: Path) -> None:
    sparse, meas = build_scene(tmp_path)
    rep = compute_scale(sparse, meas, ScaleOptions(object_id=1))
    assert rep.status == "ok"
    assert rep.scale_factor == pytest.approx(1 / A, rel=1e-3)
    by = {p.name: p for p in rep.pairs}
    assert by["length"].used_for == "scale" and by["width"].used_for == "scale"
    assert by["height"].used_for == "holdout"
    assert rep.holdout_error_mm < 0.01 and rep.holdout_error_pct < 0.05
    assert by["height"].reproj_px < 0.01 and by["height"].n_views == 12
    assert not by["hidden"].ok and "1 registered image" in by["hidden"].reason
    assert "other" not in by  # another object's pair


def test_noise_outlier_click_and_explicit_pairs(tmp_path: Path) -> None:
    sparse, meas = build_scene(tmp_path, n_views=16, noise_px=0.3, bad_click=True)
    rep = compute_scale(sparse, meas, ScaleOptions(object_id=1, scale_pairs=("length",),
                                                   holdout=("width", "height")))
    by = {p.name: p for p in rep.pairs}
    assert by["length"].n_views == 15  # the bad click was rejected
    assert rep.scale_factor == pytest.approx(1 / A, rel=3e-3)
    assert rep.n_holdout_pairs == 2 and rep.holdout_error_pct < 0.5
    with pytest.raises(ConfigError, match="no pair named"):
        compute_scale(sparse, meas, ScaleOptions(scale_pairs=("girth",)))


def test_cli_writes_scaled_cloud_or_na(tmp_path: Path) -> None:
    sparse, meas = build_scene(tmp_path)
    pts = np.random.default_rng(1).normal(size=(100, 3))
    write_ply(tmp_path / "cloud.ply", pts, np.zeros((100, 3), np.uint8))
    rc = main(["scale", str(tmp_path / "cloud.ply"), "--model", str(sparse), "--measurements",
               str(meas), "--out", str(tmp_path / "s.ply"), "--report", str(tmp_path / "s.json"),
               "--object-id", "1"])
    rep = json.loads((tmp_path / "s.json").read_text())
    xyz, rgb = read_ply(tmp_path / "s.ply")
    assert rc == 0 and rep["units"] == "mm" and rgb is not None
    np.testing.assert_allclose(xyz, pts * rep["scale_factor"], rtol=1e-6, atol=1e-4)
    # only the unmeasurable pair: NA report, no scaled cloud
    rc = main(["scale", str(tmp_path / "cloud.ply"), "--model", str(sparse), "--measurements",
               str(meas), "--out", str(tmp_path / "n.ply"), "--report", str(tmp_path / "n.json"),
               "--scale-pairs", "hidden"])
    rep = json.loads((tmp_path / "n.json").read_text())
    assert rc == 0 and rep["status"] == "NA" and "hidden" in rep["reason"]
    # NA still leaves the workflow's file in place, with no points in it.
    assert len(read_ply(tmp_path / "n.ply")[0]) == 0


def test_scale_cameras(tmp_path: Path) -> None:
    (tmp_path / "cameras.csv").write_text("image,tx,cx_world,cy_world,cz_world,qw\na.jpg,1,2,3,4,1\n")
    df = scale_cameras(tmp_path / "cameras.csv", 10.0)
    assert df.loc[0, "cx_world"] == 20 and df.loc[0, "tx"] == 10 and df.loc[0, "qw"] == 1


def test_scale_that_fails_verification_is_na(tmp_path: Path) -> None:
    """A held-out pair far off the measured distance means a deformed cloud: no mm from it."""
    sparse, meas = build_scene(tmp_path)
    data = json.loads(meas.read_text())
    for p in data["pairs"]:
        if p["name"] == "height":
            p["distance_mm"] *= 1.10  # the cloud disagrees with this pair by 10 %
    meas.write_text(json.dumps(data))
    rep = compute_scale(sparse, meas, ScaleOptions(object_id=1))
    assert rep.status == "NA" and "height" in rep.reason and "verification" in rep.reason
    assert rep.scale_factor is None  # an NA report carries no factor anyone could use
    assert rep.holdout_error_pct == pytest.approx(100 - 100 / 1.1, abs=0.1)  # absolute
    kept = compute_scale(sparse, meas, ScaleOptions(object_id=1, max_holdout_error_pct=None))
    assert kept.status == "ok"


def test_report_has_every_key_of_the_contract(tmp_path: Path) -> None:
    sparse, meas = build_scene(tmp_path)
    write_ply(tmp_path / "cloud.ply", np.zeros((3, 3)))
    scale_cloud(tmp_path / "cloud.ply", sparse, meas, tmp_path / "s.ply", tmp_path / "s.json",
                ScaleOptions(object_id=1))
    rep = json.loads((tmp_path / "s.json").read_text())
    assert list(rep) == [f.name for f in dataclasses.fields(ScaleReport)]
    assert list(rep["pairs"][0]) == [f.name for f in dataclasses.fields(PairResult)]
    section = (Path(__file__).parents[1] / "docs" / "contracts.md").read_text().split(
        "### scale.json")[1].split("###")[0]
    for key in [*rep, *rep["pairs"][0]]:
        assert f"`{key}`" in section, f"scale.json key {key} is not in docs/contracts.md"


def _edit(meas: Path, change) -> None:
    data = json.loads(meas.read_text())
    change(data)
    meas.write_text(json.dumps(data))


def _length(data: dict) -> dict:
    return next(p for p in data["pairs"] if p["name"] == "length")


@pytest.mark.parametrize("change, message", [
    (lambda d: _length(d).update(distance_mm=0), "pair 'length' distance_mm: 0 is not a positive"),
    (lambda d: _length(d).update(distance_mm=-71.0), "distance_mm: -71.0 is not a positive"),
    (lambda d: _length(d).update(distance_mm="71 mm"), "distance_mm: '71 mm' is not a number"),
    (lambda d: _length(d).update(distance_mm=float("nan")), "distance_mm: nan is not a finite"),
    (lambda d: _length(d).update(distance_mm=True), "distance_mm: True is not a number"),
    (lambda d: _length(d)["observations"][0].update(frame="x"), "observations.0. frame: 'x'"),
    (lambda d: _length(d)["observations"][1].update(p1_px=[1.0]), "observations.1. p1_px"),
    (lambda d: _length(d)["observations"][1].update(p2_px=[1.0, None]), "p2_px: None is not"),
    (lambda d: _length(d).update(observations="frame 1"), "observations: 'frame 1' is not a list"),
    (lambda d: _length(d).update(object_id="1"), "object_id: '1' is not an integer"),
    (lambda d: _length(d).pop("distance_mm"), "lacks 'distance_mm'"),
    (lambda d: d.update(pairs=["length", "width"]), r"pairs\[0\] is 'length', not an object"),
    (lambda d: d.update(pairs="length"), "'pairs' is 'length', not a list"),
    (lambda d: d.update(units="cm"), "units 'cm'"),
    (lambda d: _length(d).update(name="width"), "appear more than once"),
])
def test_bad_measurements_name_the_file_and_field(tmp_path: Path, change, message) -> None:
    """Never an ok scale from a bad sheet (a negative distance once gave factor -67, ok)."""
    sparse, meas = build_scene(tmp_path)
    _edit(meas, change)
    with pytest.raises(InputError, match=message) as err:
        compute_scale(sparse, meas, ScaleOptions(object_id=1))
    assert str(meas) in str(err.value)
    # the CLI says it without a traceback and writes nothing
    write_ply(tmp_path / "cloud.ply", np.zeros((3, 3)))
    rc = main(["scale", str(tmp_path / "cloud.ply"), "--model", str(sparse), "--measurements",
               str(meas), "--out", str(tmp_path / "s.ply"), "--report", str(tmp_path / "s.json")])
    assert rc == 2 and not (tmp_path / "s.json").exists()


def test_scale_is_never_ok_with_a_bad_factor(tmp_path: Path, monkeypatch) -> None:
    """A model whose triangulated distances are not finite gives NA, never an ok NaN scale."""
    import subscene.reconstruction.scale as scale_mod

    sparse, meas = build_scene(tmp_path)
    real = scale_mod.measure_pair

    def broken(pair, views, o):
        res = real(pair, views, o)
        if res.ok:
            res.sfm_distance = -res.sfm_distance  # a mirrored model
        return res

    monkeypatch.setattr(scale_mod, "measure_pair", broken)
    rep = compute_scale(sparse, meas, ScaleOptions(object_id=1))
    assert rep.status == "NA" and rep.scale_factor is None and "not a positive" in rep.reason
