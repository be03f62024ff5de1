"""Scene generator: ground truth agrees with the rendered pixels, sizes match the paper."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from subscene.core.errors import ConfigError
from subscene.core.mot import read_gt
from subscene.core.video import probe, read_frames
from subscene.synth import OBJECTS, SceneFiles, SynthOptions, build_scene, generate, render_frames
from subscene.synth.cli import configure_parser, parse_size, run_cli
from subscene.synth.measurements import project

TINY = dict(width=160, height=120, frames=12)


@pytest.fixture(scope="module")
def controlled(tmp_path_factory) -> SceneFiles:
    return generate("controlled", tmp_path_factory.mktemp("c") / "scene",
                    SynthOptions(seed=1, **TINY))


@pytest.fixture(scope="module")
def multi(tmp_path_factory) -> SceneFiles:
    return generate("multi", tmp_path_factory.mktemp("m") / "scene",
                    SynthOptions(seed=2, width=320, height=180, frames=48))


@pytest.fixture(scope="module")
def variety(tmp_path_factory) -> SceneFiles:
    """Three objects, two of them look-alike trucks, a longer exit and occlusion, seen from
    high enough that the demo's panel would not hide the last one."""
    return generate("multi", tmp_path_factory.mktemp("v") / "scene",
                    SynthOptions(objects=("truck", "car", "truck"), object_seeds=(1, 2, 3),
                                 width=240, height=136, frames=60, exit_frames=7,
                                 occlusion_frames=6, elevation_deg=30.0, log_every=0))


def _masks(files: SceneFiles) -> dict[int, np.ndarray]:
    return {int(p.stem): cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            for p in sorted(files.masks_dir.glob("*.png"))}


@pytest.mark.filterwarnings("ignore:Operation with tuple is deprecated")  # inside motmetrics
def test_layout_follows_the_contract(controlled: SceneFiles):
    f = controlled
    scene = json.loads(f.scene_json.read_text())
    assert {k: scene[k] for k in ("kind", "objects", "seed", "frames", "width", "height")} == {
        "kind": "controlled", "objects": ["truck"], "seed": 1, "frames": 12, "width": 160,
        "height": 120}
    info = probe(f.video)
    assert (info.width, info.height, info.n_frames) == (160, 120, 12)
    cam = json.loads(f.camera_json.read_text())
    assert cam["model"] == "PINHOLE" and cam["width"] == 160 and cam["fx"] > 0
    objs = json.loads(f.objects_json.read_text())
    assert objs["1"]["name"] == "truck" and (f.gt_dir / objs["1"]["mesh"]).is_file()
    poses = json.loads(f.poses_json.read_text())["frames"]
    assert [p["frame"] for p in poses] == list(range(1, 13))
    assert np.asarray(poses[0]["objects"]["1"]).shape == (4, 4)
    masks = _masks(f)
    assert sorted(masks) == list(range(1, 13)) and masks[1].dtype == np.uint8
    assert set(np.unique(masks[1])) == {0, 1}
    assert not list(f.root.parent.glob(".scene.*")), "temporary folder left behind"
    mm = pytest.importorskip("motmetrics")
    assert len(mm.io.loadtxt(str(f.gt_txt), fmt="mot15-2D")) == len(read_gt(f.gt_txt)) == 12


def test_same_seed_gives_identical_frames_and_other_seed_differs():
    def frames(seed: int) -> list[np.ndarray]:
        scene = build_scene("uncontrolled", ["car"], seed, 3, 160, 120, 1.0, 0.5, None)
        try:
            return [fr.rgb.copy() for _, fr in render_frames(scene)]
        finally:
            scene.release()

    a, b, c = frames(4), frames(4), frames(5)
    assert all(x.tobytes() == y.tobytes() for x, y in zip(a, b, strict=True))
    assert any(x.tobytes() != z.tobytes() for x, z in zip(a, c, strict=True))


def test_generate_is_deterministic_on_disk(controlled: SceneFiles, tmp_path: Path):
    again = generate("controlled", tmp_path / "again", SynthOptions(seed=1, **TINY))
    for rel in ("gt/gt.txt", "gt/measurements.json", "gt/poses.json", "gt/masks/000007.png",
                "gt/meshes/truck.ply"):
        first = (controlled.root / rel).read_bytes()
        assert first and (again.root / rel).read_bytes() == first, rel
    a, b = read_frames(controlled.video, [1, 12]), read_frames(again.video, [1, 12])
    assert all(np.array_equal(a[k], b[k]) for k in (1, 12))


@pytest.mark.parametrize("scene_name", ["controlled", "multi", "variety"])
def test_gt_boxes_are_tight_boxes_of_the_instance_masks(scene_name: str, request):
    files: SceneFiles = request.getfixturevalue(scene_name)
    gt = read_gt(files.gt_txt)
    masks = _masks(files)
    seen = set()
    for r in gt.itertuples():
        ys, xs = np.nonzero(masks[r.frame] == r.id)
        assert (r.left, r.top, r.width, r.height) == (
            xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)
        assert 0 < r.visibility <= 1
        seen.add((r.frame, r.id))
    for frame, m in masks.items():
        for obj_id in np.unique(m[m > 0]):
            assert (frame, int(obj_id)) in seen, f"frame {frame} id {obj_id} has pixels, no row"


def test_render_matches_camera_and_poses(controlled: SceneFiles):
    """Projecting the GT mesh with camera.json and poses.json lands on the rendered box."""
    cam = json.loads(controlled.camera_json.read_text())
    poses = json.loads(controlled.poses_json.read_text())["frames"]
    verts = OBJECTS["truck"].mesh().vertices
    gt = read_gt(controlled.gt_txt).set_index("frame")

    class C:
        fx, fy, cx, cy = cam["fx"], cam["fy"], cam["cx"], cam["cy"]

    for p in poses:
        uv, _ = project(np.asarray(p["objects"]["1"]), C, verts)
        r = gt.loc[p["frame"]]
        # Rendered pixels are those whose centres fall inside the projected silhouette: the box
        # lies inside the projected extent (a half-pixel convention slip breaks this) and loses
        # at most a pixel-and-a-half sliver at each side.
        lo, hi = uv.min(axis=0), uv.max(axis=0)
        right, bottom = r.left + r.width - 1, r.top + r.height - 1
        assert lo[0] - 0.01 <= r.left <= lo[0] + 1.5 and lo[1] - 0.01 <= r.top <= lo[1] + 1.5
        assert hi[0] - 1.5 <= right <= hi[0] + 0.01 and hi[1] - 1.5 <= bottom <= hi[1] + 0.01


@pytest.mark.parametrize("name", sorted(OBJECTS))
def test_mesh_matches_the_paper_sizes(name: str):
    spec = OBJECTS[name]
    mesh = spec.mesh()
    np.testing.assert_allclose(mesh.size, spec.size_mm, rtol=0.03)
    lo, hi = mesh.bounds
    assert abs(lo[2]) < 1e-6 and abs(lo[0] + hi[0]) < 1e-6 and abs(lo[1] + hi[1]) < 1e-6
    assert len(mesh.faces) > 2000  # finely tessellated for vertex colours


def test_mesh_ply_is_a_coloured_triangle_mesh_in_mm(controlled: SceneFiles):
    o3d = pytest.importorskip("open3d")
    m = o3d.io.read_triangle_mesh(str(controlled.meshes["truck"]))
    assert len(m.triangles) == len(OBJECTS["truck"].mesh().faces)
    assert m.has_vertex_colors()
    size = np.asarray(m.get_max_bound()) - np.asarray(m.get_min_bound())
    np.testing.assert_allclose(size, [71, 31, 26], rtol=0.01)
    # Textured: many distinct colours, not one flat paint.
    assert len(np.unique(np.round(np.asarray(m.vertex_colors) * 255), axis=0)) > 500


@pytest.mark.parametrize("scene_name", ["controlled", "multi", "variety"])
def test_measurement_pairs_reproject_onto_the_object(scene_name: str, request):
    files: SceneFiles = request.getfixturevalue(scene_name)
    cam = json.loads(files.camera_json.read_text())
    poses = {p["frame"]: p["objects"] for p in json.loads(files.poses_json.read_text())["frames"]}
    meas = json.loads(files.measurements_json.read_text())
    assert meas["units"] == "mm"
    masks = _masks(files)
    K = np.array([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1]])
    ids = {int(k) for k in json.loads(files.objects_json.read_text())}
    for obj_id in ids:
        pairs = [p for p in meas["pairs"] if p["object_id"] == obj_id]
        assert len(pairs) >= 3
        assert sum(bool(p["observations"]) for p in pairs) >= 3
        ends = [tuple(p[k]) for p in pairs for k in ("p1", "p2")]
        assert len(set(ends)) == len(ends), "pairs share an endpoint: not independent checks"
        for p in pairs:
            p1, p2 = np.asarray(p["p1"]), np.asarray(p["p2"])
            assert p["distance_mm"] == pytest.approx(np.linalg.norm(p2 - p1), abs=1e-3)
            assert p["distance_mm"] > 10
            for ob in p["observations"]:
                T = np.asarray(poses[ob["frame"]][str(obj_id)])
                for pt, px in ((p1, ob["p1_px"]), (p2, ob["p2_px"])):
                    x = K @ (T[:3, :3] @ pt + T[:3, 3])
                    assert np.hypot(*(x[:2] / x[2] - px)) < 0.5
                    u, v = int(round(px[0])), int(round(px[1]))
                    assert masks[ob["frame"]][v, u] == obj_id


def test_multi_has_exit_reentry_and_occlusion(multi: SceneFiles):
    gt = read_gt(multi.gt_txt)
    n = json.loads(multi.scene_json.read_text())["frames"]
    objs = json.loads(multi.objects_json.read_text())
    assert (objs["1"]["name"], objs["2"]["name"]) == ("truck", "car")
    frames2 = set(gt[gt.id == 2].frame)
    gone = sorted(set(range(1, n + 1)) - frames2)
    assert gone, "object 2 never leaves the view"
    assert min(frames2) < gone[0] and max(frames2) > gone[-1], "object 2 does not come back"
    # Two losses of the car: the exit at the right edge, then the panel hiding it in place.
    runs = np.split(np.array(gone), np.flatnonzero(np.diff(gone) > 1) + 1)
    assert len(runs) == 2, runs
    car = gt[gt.id == 2].set_index("frame")
    exit_run, hidden_run = runs
    assert car.loc[exit_run[0] - 1, "left"] + car.loc[exit_run[0] - 1, "width"] >= 319
    # hidden in the middle of the picture, not at the border: the panel, not the exit
    before, after = car.loc[hidden_run[0] - 1], car.loc[hidden_run[-1] + 1]
    assert before.left + before.width < 319 and after.left + after.width < 319
    truck = gt[gt.id == 1]
    assert len(truck) == n
    # The truck never touches the border, so its visibility < 1 comes from the pillar in front.
    inner = truck[(truck.left > 0) & (truck.left + truck.width < 320)]
    assert inner.visibility.min() < 0.7


def test_orbit_moves_the_camera_and_uncontrolled_has_a_background(tmp_path: Path):
    orbit = generate("orbit", tmp_path / "o", SynthOptions(**TINY))
    poses = json.loads(orbit.poses_json.read_text())["frames"]
    t0, t6 = (np.asarray(poses[k]["objects"]["1"]) for k in (0, 6))
    assert not np.allclose(t0, t6)
    assert len(read_gt(orbit.gt_txt)) == 12
    unc = generate("uncontrolled", tmp_path / "u", SynthOptions(**TINY))
    # The wall above the (matt-black) turntable: rich background, not black.
    frame, mask = read_frames(unc.video, [1])[1], _masks(unc)[1]
    top = frame.shape[0] // 3
    bg = frame[:top][mask[:top] == 0]
    assert (bg.max(axis=1) > 40).mean() > 0.9
    ctl = generate("controlled", tmp_path / "c", SynthOptions(**TINY))
    frame = read_frames(ctl.video, [1])[1]
    assert (frame[:15].max(axis=2) < 20).mean() > 0.95  # black above the turntable


def _cli(*argv: str) -> int:
    p = argparse.ArgumentParser()
    configure_parser(p)
    return run_cli(p.parse_args(list(argv)))


def test_bad_inputs_give_clear_errors(tmp_path: Path):
    with pytest.raises(ConfigError, match="unknown object 'tractor'.*truck"):
        generate("controlled", tmp_path / "x", SynthOptions(objects=("tractor",), **TINY))
    with pytest.raises(ConfigError, match="unknown scene kind"):
        generate("spiral", tmp_path / "x", SynthOptions(**TINY))
    with pytest.raises(ConfigError, match="two or three objects"):
        generate("multi", tmp_path / "x", SynthOptions(objects=("truck",), **TINY))
    with pytest.raises(ConfigError, match="two or three objects"):
        generate("multi", tmp_path / "x", SynthOptions(objects=("truck",) * 4, **TINY))
    with pytest.raises(ConfigError, match="one texture seed per object"):
        generate("multi", tmp_path / "x", SynthOptions(object_seeds=(1,), **TINY))
    with pytest.raises(ConfigError, match="--exit shapes the multi scene"):
        generate("controlled", tmp_path / "x", SynthOptions(exit_frames=5, **TINY))
    with pytest.raises(ConfigError, match="--occlusion must be at least 1"):
        generate("multi", tmp_path / "x", SynthOptions(occlusion_frames=0, **TINY))
    with pytest.raises(ConfigError, match="give more --frames"):
        generate("multi", tmp_path / "x", SynthOptions(occlusion_frames=30, **TINY))
    with pytest.raises(ConfigError, match="integers separated by commas"):
        _cli("--kind", "multi", "--out", str(tmp_path / "x"), "--object-seeds", "a,b")
    with pytest.raises(ConfigError, match="frames must be at least 1"):
        generate("controlled", tmp_path / "x", SynthOptions(frames=0, width=160, height=120))
    with pytest.raises(ConfigError, match="WIDTHxHEIGHT"):
        parse_size("640by480")
    assert parse_size("640x480") == (640, 480)
    with pytest.raises(ConfigError, match="WIDTHxHEIGHT"):
        _cli("--kind", "controlled", "--out", str(tmp_path / "x"), "--size", "big")
    with pytest.raises(ConfigError, match="even"):
        _cli("--kind", "controlled", "--out", str(tmp_path / "x"), "--size", "161x120")
    # A folder that is not a generated scene is never replaced.
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "notes.txt").write_text("keep me")
    with pytest.raises(ConfigError, match="not a generated scene"):
        generate("controlled", precious, SynthOptions(**TINY))
    assert (precious / "notes.txt").read_text() == "keep me"
    assert not (tmp_path / "x").exists()


def test_cli_writes_a_scene(tmp_path: Path, capsys):
    assert _cli("--kind", "controlled", "--object", "banana", "--out", str(tmp_path / "b"),
                "--size", "160x120", "--frames", "4", "--seed", "3") == 0
    scene = json.loads((tmp_path / "b" / "scene.json").read_text())
    assert scene["objects"] == ["banana"] and scene["frames"] == 4
    assert str(tmp_path / "b") in capsys.readouterr().out


def test_visibility_counts_the_part_outside_the_image(tmp_path: Path):
    """A truck too big for the frame: boxes clip to the image, visibility drops below 1."""
    f = generate("controlled", tmp_path / "big", SynthOptions(fill=1.3, **TINY))
    gt = read_gt(f.gt_txt)
    assert len(gt) == 12
    assert (gt.left >= 0).all() and (gt.left + gt.width <= 160).all()
    clipped = gt[(gt.left == 0) | (gt.left + gt.width == 160)]
    assert len(clipped) and (clipped.visibility < 0.95).all()


def test_gt_surface_drops_faces_buried_between_primitives():
    spec = OBJECTS["truck"]
    surface, drawn = spec.mesh(), spec.render_mesh()
    np.testing.assert_allclose(surface.size, drawn.size)
    assert len(surface.faces) < 0.8 * len(drawn.faces)
    # The chassis top under the cargo box (z = 11 mm; heights are not stretched) is buried:
    # drawn, but not part of the surface.
    def under_cargo(m):
        c = m.vertices[m.faces].mean(axis=1)
        return ((np.abs(c[:, 2] - 11.0) < 1e-3) & (np.abs(c[:, 1]) < 10) & (c[:, 0] < 0)).sum()

    assert under_cargo(drawn) > 100 and under_cargo(surface) == 0


def test_antialiasing_smooths_colour_without_moving_it():
    def first(aa: int):
        scene = build_scene("controlled", ["truck"], 0, 1, 160, 120, 1.0, 0.5, None)
        try:
            return next(render_frames(scene, antialias=aa))[1]
        finally:
            scene.release()

    plain, smooth = first(1), first(2)
    assert np.array_equal(plain.ids, smooth.ids)  # ground truth is not supersampled
    grey = [f.rgb.astype(float).mean(axis=2) for f in (plain, smooth)]
    assert np.abs(grey[0] - grey[1]).mean() < 8
    # Best aligned unshifted: a half-sample slip in the supersampled camera (0.25 px here)
    # makes one of the quarter-pixel shifts fit better than none.
    from scipy import ndimage

    err = {d: np.abs(ndimage.shift(grey[1], (d, d), order=1) - grey[0])[5:-5, 5:-5].mean()
           for d in (-0.25, 0.0, 0.25)}
    assert err[0.0] < 0.8 * min(err[-0.25], err[0.25]), err


def test_scene_seed_changes_background_and_placement_not_the_object():
    # 64x48: every placement renders the car at the coarsest texture voxel (2 mm), so the
    # volumes are comparable (the generator resamples textures with the object's pixel size).
    a = build_scene("uncontrolled", ["car"], 0, 2, 64, 48, 1.0, 0.5, None)
    b = build_scene("uncontrolled", ["car"], 0, 2, 64, 48, 1.0, 0.5, None, scene_seed=5)
    multi = build_scene("multi", ["car", "car"], 0, 2, 64, 36, 1.0, 0.5, None)
    try:
        assert np.array_equal(a.objects[0].volume.rgb, b.objects[0].volume.rgb)
        assert not np.allclose(a.objects[0].models[0], b.objects[0].models[0])  # start angle
        # The texture is the toy's, not the scene ID's: two cars are the same car twice.
        assert np.array_equal(multi.objects[0].volume.rgb, multi.objects[1].volume.rgb)
    finally:
        a.release()
        b.release()
        multi.release()
    fa = [fr.rgb for _, fr in render_frames(build_scene("uncontrolled", ["car"], 0, 1, 160, 120,
                                                        1.0, 0.5, None))]
    fb = [fr.rgb for _, fr in render_frames(build_scene("uncontrolled", ["car"], 0, 1, 160, 120,
                                                        1.0, 0.5, None, scene_seed=5))]
    assert np.abs(fa[0].astype(int) - fb[0].astype(int)).mean() > 10


def _lost_runs(files: SceneFiles, obj_id: int) -> list[np.ndarray]:
    gt = read_gt(files.gt_txt)
    n = json.loads(files.scene_json.read_text())["frames"]
    gone = sorted(set(range(1, n + 1)) - set(gt[gt.id == obj_id].frame))
    return np.split(np.array(gone), np.flatnonzero(np.diff(gone) > 1) + 1) if gone else []


def test_three_objects_look_alikes_and_asked_exit_and_occlusion(variety: SceneFiles):
    objs = json.loads(variety.objects_json.read_text())
    assert [objs[k]["name"] for k in ("1", "2", "3")] == ["truck", "car", "truck"]
    assert [objs[k]["texture_seed"] for k in ("1", "2", "3")] == [1, 2, 3]
    # Each look-alike has its own mesh file, coloured by its own texture; the car keeps its name.
    assert [objs[k]["mesh"] for k in ("1", "2", "3")] == [
        "meshes/truck-1.ply", "meshes/car.ply", "meshes/truck-3.ply"]
    assert sorted(variety.meshes) == ["car", "truck-1", "truck-3"]
    a, b = (variety.meshes[k].read_bytes() for k in ("truck-1", "truck-3"))
    assert len(a) == len(b) and a != b
    scene = json.loads(variety.scene_json.read_text())
    assert (scene["object_seeds"], scene["exit_frames"], scene["occlusion_frames"]) == (
        [1, 2, 3], 7, 6)
    gt = read_gt(variety.gt_txt)
    assert (gt[gt.id == 1].frame.nunique(), gt[gt.id == 2].frame.nunique()) == (60, 60)
    # The last object: out of view at the right edge, then hidden by the panel, each for the
    # asked number of frames (within two: a sliver thinner than a pixel shows nothing).
    exit_run, hidden_run = _lost_runs(variety, 3)
    assert abs(len(exit_run) - 7) <= 2 and abs(len(hidden_run) - 6) <= 2
    last = gt[gt.id == 3].set_index("frame")
    assert last.loc[exit_run[0] - 1, "left"] + last.loc[exit_run[0] - 1, "width"] == 240
    before = last.loc[hidden_run[0] - 1]
    assert before.left + before.width < 240


def test_look_alikes_differ_and_default_scene_json_is_unchanged(tmp_path: Path):
    scene = build_scene("multi", ["car", "car"], 0, 2, 64, 36, 1.0, 0.5, None,
                        object_seeds=[4, 5])
    try:
        assert not np.array_equal(scene.objects[0].volume.rgb, scene.objects[1].volume.rgb)
    finally:
        scene.release()
    f = generate("multi", tmp_path / "m", SynthOptions(width=64, height=36, frames=2))
    keys = set(json.loads(f.scene_json.read_text()))
    assert not keys & {"object_seeds", "exit_frames", "occlusion_frames"}
    assert "texture_seed" not in json.loads(f.objects_json.read_text())["2"]
