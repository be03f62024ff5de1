"""Reference cleaning (turntable, background, outliers, far cluster) and object dimensions."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from support.meshes import toy_truck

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
    write_ply(tmp_path / "ctrl.ply", pts, np.full((len(pts), 3), 150, np.uint8))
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


def _orbit(n: int = 12) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([300 * np.cos(a), 300 * np.sin(a), np.full(n, 150.0)])


def test_black_turntable_slab_goes_by_its_colour() -> None:
    """CPU stereo on a matt-black turntable gives a slab millimetres thick, into which the
    object's base sinks: a plane fit leaves most of it (the demo's broccoli measured 140 x 138
    x 38 mm, the disc). The slab's points are black; the object's are not."""
    rng = np.random.default_rng(7)
    obj = toy_truck(30000, rng)
    obj = obj[obj[:, 2] > 0.3]
    a = rng.uniform(0, 2 * np.pi, 40000)
    r = 80 * np.sqrt(rng.uniform(0, 1, 40000))
    slab = np.column_stack([r * np.cos(a), r * np.sin(a), rng.uniform(-4, 3, 40000)])
    pts = np.concatenate([obj, slab])
    rgb = np.concatenate([rng.integers(60, 250, (len(obj), 3)),
                          rng.integers(0, 16, (len(slab), 3))]).astype(np.uint8)
    keep, rep = clean_arrays(pts, ReferenceOptions(), _orbit(), rgb)
    assert keep[len(obj):].mean() < 0.01 and keep[:len(obj)].mean() > 0.95
    assert rep["n_after_dark"] == len(obj)
    d = rep["dimensions"]
    assert (d["length"], d["width"], d["height"]) == pytest.approx((72, 31, 32), abs=1.0)
    _, blind = clean_arrays(pts, ReferenceOptions(dark_max=0), _orbit(), rgb)
    assert blind["dimensions"]["length"] > 100  # without the colour: the disc


def test_a_part_next_to_the_body_stays_a_far_blob_goes() -> None:
    """A broccoli's stem: stereo leaves a gap under the head, and DBSCAN makes it a cluster of
    its own; it is beside the body and substantial, so it stays. A far blob does not."""
    rng = np.random.default_rng(8)
    head = rng.normal(0, 1, (30000, 3))
    head = head / np.linalg.norm(head, axis=1, keepdims=True) * 30 + [0, 0, 70]
    a = rng.uniform(0, 2 * np.pi, 4000)
    stem = np.column_stack([8 * np.cos(a), 8 * np.sin(a), rng.uniform(0, 36, 4000)])
    far = rng.normal([250, 0, 50], 8, (2000, 3))
    pts = np.concatenate([head, stem, far])
    keep, rep = clean_arrays(pts, ReferenceOptions(sor_neighbors=0), _orbit())
    assert keep[:34000].mean() > 0.98 and not keep[34000:].any()
    assert rep["dimensions"]["height"] == pytest.approx(100, abs=1.5)


def test_dimensions_are_measured_on_the_surface_not_its_noise() -> None:
    """Noise across the surface puts the extreme points outside it; projected onto their
    neighbours' plane, the box measures its size."""
    rng = np.random.default_rng(9)
    box = _box_points((71, 31, 26), 60000, rng)
    # stereo noise runs along the viewing rays, across the surface: along each face's normal
    lo, hi = np.array([-35.5, -15.5, 0]), np.array([35.5, 15.5, 26])
    on_face = np.isclose(box, lo) | np.isclose(box, hi)
    box = box + on_face * rng.normal(0, 0.3, box.shape)
    opts = ReferenceOptions(plane=False, sor_neighbors=0, cluster=False)
    _, raw = clean_arrays(box, replace(opts, surface_k=0))
    _, surface = clean_arrays(box, opts)
    true = np.array([71, 31, 26])
    err = {name: np.abs([r["dimensions"][k] for k in ("length", "width", "height")] - true)
           for name, r in (("raw", raw), ("surface", surface))}
    # raw: 2.2-2.3 mm over in each dimension; on the surface about half of that
    assert err["raw"].min() > 2.0 and (err["surface"] < 0.55 * err["raw"]).all()
    assert surface["dimensions"]["surface_k"] == 30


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
    assert by_report["n_output"] == by_factor["n_output"] > 0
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


def test_dimensions_of_a_box_turned_a_few_degrees_against_the_cloud_axes() -> None:
    """The footprint's raster pulls edge orientations towards its own rows and columns: the
    demo truck, turned 9 degrees, read 0.5 degrees and measured 33.6 of its 31 mm wide."""
    rng = np.random.default_rng(3)
    box = _box_points((71, 31, 26), 60000, rng)
    for angle in (2.5, 9, 47, 81, 88.5):
        spin = Rotation.from_euler("z", angle, degrees=True).as_matrix()
        d = dimensions(box @ spin.T, up=np.array([0, 0, 1.0]))
        assert d["method"].endswith("outline")
        assert (d["length"], d["width"]) == pytest.approx((71, 31), abs=0.1), angle


def test_a_round_footprint_is_measured_as_a_caliper_reads_it() -> None:
    """A bumpy disc has no sides to align a box with; its longest extent and the extent
    across it are what a caliper reads, whichever way the disc is turned."""
    rng = np.random.default_rng(6)
    phi = rng.uniform(0, 2 * np.pi, 40000)
    radius = 45 * (1 + 0.04 * np.cos(7 * phi) + 0.02 * np.cos(3 * phi))
    z = rng.uniform(0, 60, len(phi))
    disc = np.column_stack([radius * np.cos(phi), radius * np.sin(phi), z])
    turns = np.radians(np.arange(0, 180, 0.05))
    widest = np.ptp(disc[:, :2] @ np.stack([np.cos(turns), np.sin(turns)]), axis=0).max()
    for angle in (0, 20, 61):
        spin = Rotation.from_euler("z", angle, degrees=True).as_matrix()
        d = dimensions(disc @ spin.T, up=np.array([0, 0, 1.0]))
        assert d["method"].endswith("caliper") and d["edge_contrast"] < 3
        assert d["length"] == pytest.approx(widest, abs=0.5)
        assert widest - 8 < d["width"] <= d["length"]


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


def test_dimensions_see_past_noise_correlated_over_a_stereo_window() -> None:
    """CPU stereo errs by patches a matching window wide (millimetres), so 30 neighbours share
    one offset; planes fitted among voxel means span the patch, and the box measures closer
    to its size."""
    rng = np.random.default_rng(4)
    box = _box_points((71, 31, 26), 150000, rng)
    lo, hi = np.array([-35.5, -15.5, 0]), np.array([35.5, 15.5, 26])
    on_face = np.isclose(box, lo) | np.isclose(box, hi)
    # a smooth random field with a 3 mm wavelength, SD 0.2 mm, plus some pixel noise
    w = rng.normal(size=(24, 3))
    w *= 2 * np.pi / 3.0 / np.linalg.norm(w, axis=1, keepdims=True)
    field = np.cos(box @ w.T + rng.uniform(0, 2 * np.pi, 24)).sum(1) * 0.2 / np.sqrt(12)
    box = box + on_face * (field[:, None] + rng.normal(0, 0.05, box.shape))
    opts = ReferenceOptions(plane=False, sor_neighbors=0, cluster=False)
    true = np.array([71, 31, 26])
    err = {}
    for voxel in (0.0, 4.0):
        _, rep = clean_arrays(box, replace(opts, surface_voxel=voxel))
        err[voxel] = np.abs([rep["dimensions"][k] for k in ("length", "width", "height")] - true)
    assert err[4.0].mean() < 0.8 * err[0.0].mean()
    assert rep["dimensions"]["surface_voxel"] == 4.0


def _plate(rng: np.random.Generator, lo, hi, density: float = 8.0) -> np.ndarray:
    """Points on an axis-aligned rectangle (one of ``hi - lo`` is 0), ``density`` per mm^2."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    ext = hi - lo
    flat = int(np.argmin(ext))
    p = rng.uniform(lo, hi, (int(np.prod(np.delete(ext, flat)) * density), 3))
    p[:, flat] = lo[flat]
    return p


def test_a_flat_part_of_the_object_is_not_a_turntable() -> None:
    """With the turntable gone (CPU stereo drops black points), the widest plane left may be
    a flat part of the object with most of the object on the cameras' side: a plane through
    the demo airplane's wings and tailplane (92 % of the points above it), where it measured
    17.6 of its 27 mm. The object covers most of such a plane (ring fraction 0.20 there); a
    turntable reaches well past it (0.5-0.9)."""
    rng = np.random.default_rng(5)
    box = [_plate(rng, (-30, -15, 5), (30, 15, 5)) * [1, 1, 0] + [0, 0, 25]]  # lid
    box += [_plate(rng, (-30, y, 5), (30, y, 25)) for y in (-15, 15)]
    box += [_plate(rng, (x, -15, 5), (x, 15, 25)) for x in (-30, 30)]
    stand = _plate(rng, (-32, -17, 5), (32, 17, 5))  # the plate the box stands on
    legs = [_plate(rng, (x - 2, y, 0.5), (x + 2, y, 5)) for x in (-30, 30) for y in (-17, 17)]
    pts = np.concatenate(box + [stand] + legs)
    pts += rng.normal(0, 0.05, pts.shape)
    keep, rep = clean_arrays(pts, ReferenceOptions(), _orbit())
    assert not any(c["accepted"] for c in rep["plane_candidates"])
    assert keep.mean() > 0.95
    assert rep["dimensions"]["height"] == pytest.approx(24.5, abs=0.5)
    # the old threshold took the plate and cut the legs
    _, cut = clean_arrays(pts, ReferenceOptions(min_ring_fraction=0.1), _orbit())
    assert cut["dimensions"]["height"] < 21
