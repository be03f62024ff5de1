"""subscene.reconstruction.stereo: CPU stereo densification of a sparse model of a rendered turntable."""

from __future__ import annotations

import numpy as np
import pycolmap
import pytest
from support.turntable import gt_alignment, render_turntable, surface_distance, turntable_pose

from subscene.core.colmap_io import camera_rows, points_arrays, write_cameras_csv
from subscene.reconstruction.fusion import drop_dark_points, statistical_outliers
from subscene.reconstruction.options import DensifyOptions
from subscene.reconstruction.reconstruct import ReconstructOptions, reconstruct
from subscene.reconstruction.stereo import densify, select_pairs
from subscene.reconstruction.views import model_views, object_extent_px, scene_centre_and_extent


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    root = tmp_path_factory.mktemp("dense")
    scene = render_turntable(root / "scene", n=20, seed=3)
    out = root / "recon"
    res = reconstruct(scene / "images", out, ReconstructOptions(dense="none"))
    assert res.ok, res.reason
    return scene, out, pycolmap.Reconstruction(str(out / "sparse"))


def _to_object_frame(scene, out, xyz):
    s, R, t, _ = gt_alignment(scene, out / "cameras.csv")
    return (s * (R @ xyz.T)).T + t


def test_dense_cloud_is_much_denser_and_on_the_surface(model):
    scene, out, rec = model
    sparse, _, _, _ = points_arrays(rec)
    cloud = densify(rec, scene / "images", scene / "masks")
    assert cloud.n_pairs >= 10
    assert len(cloud.xyz) > 20 * len(sparse)
    assert cloud.rgb.shape == cloud.xyz.shape and cloud.rgb.dtype == np.uint8
    d = surface_distance(_to_object_frame(scene, out, cloud.xyz))
    # object 150 mm across; rendered at 320x240
    assert np.median(d) < 0.8 and np.mean(d < 2.0) > 0.95
    # the box's top and sides are covered, not only the large plate
    obj = _to_object_frame(scene, out, cloud.xyz)
    on_top = np.abs(obj[:, 2] - 30.0) < 1.0
    assert on_top.sum() > 1000


def test_outline_check_removes_points_beyond_the_object(model):
    """Stereo fattens the object past its outline; those points land on black background in
    other views and go, the surface stays."""
    scene, out, rec = model
    carved = densify(rec, scene / "images")
    kept_all = densify(rec, scene / "images", options=DensifyOptions(carve_views=0))
    d_carved = surface_distance(_to_object_frame(scene, out, carved.xyz))
    d_all = surface_distance(_to_object_frame(scene, out, kept_all.xyz))
    assert len(carved.xyz) > 0.8 * len(kept_all.xyz)
    assert np.mean(d_carved > 1.0) < np.mean(d_all > 1.0)
    # what the check dropped is counted: a small share for a model that fits its images
    assert 0 < carved.n_outside < 0.2 * carved.n_consistent and kept_all.n_outside == 0


def test_a_static_occluder_does_not_carve_the_object_behind_it(model, tmp_path):
    """A pillar in front of a turning object, blacked out by the mask stage, hides a
    different part of the object in every view; without being told where it stands, the
    outline check takes it for background and drops most of the object (the multi demo's
    truck lost all of its points)."""
    import cv2

    scene, out, rec = model
    images = tmp_path / "images"
    images.mkdir()
    pillar = np.zeros((240, 320), np.uint8)
    pillar[:, 150:170] = 255
    for p in (scene / "images").iterdir():
        img = cv2.imread(str(p))
        img[pillar > 0] = 0
        cv2.imwrite(str(images / p.name), img)
    cv2.imwrite(str(tmp_path / "occluders.png"), pillar)
    blind = densify(rec, images)
    told = densify(rec, images, occluders=tmp_path / "occluders.png")
    uncarved = densify(rec, images, options=DensifyOptions(carve_views=0))
    assert blind.n_outside > 0.5 * blind.n_consistent
    assert told.n_outside < 0.2 * told.n_consistent
    assert len(told.xyz) > 0.8 * len(uncarved.xyz)
    d = surface_distance(_to_object_frame(scene, out, told.xyz))
    assert np.median(d) < 0.8 and np.mean(d < 2.0) > 0.95
    # the cut stands still while the object turns: stereo windows on it match the cut
    # (here 0.29 % of the points over 2 mm off the surface with it, 0.14 % without)
    on_cut = densify(rec, images, options=DensifyOptions(occluder_margin_px=0),
                     occluders=tmp_path / "occluders.png")
    d_cut = surface_distance(_to_object_frame(scene, out, on_cut.xyz))
    assert np.mean(d > 2.0) < 0.7 * np.mean(d_cut > 2.0)


def test_occluder_pixels_count_only_between_the_objects_own(tmp_path):
    """Static pixels beside the object are background carving must see; only those with the
    object on both sides (in their row or column) may hide it."""
    from subscene.reconstruction.outline import occluded

    outline = np.zeros((10, 12), bool)
    outline[2:8, 2:5] = outline[2:8, 7:10] = True  # the object, split by a pillar at x 5..6
    static = np.zeros_like(outline)
    static[:, 5:7] = True  # the pillar, from top to bottom
    static[2:8, 10:12] = True  # background beside the object, also always in its box
    hidden = occluded(outline, static)
    assert hidden[2:8, 5:7].all()
    assert hidden.sum() == 12  # not above or below the object, not beside it
    outline[2:8, 5:7] = True
    assert not occluded(outline, static).any()  # the object's own pixels are never hidden


def test_vertical_pairs_are_matched_too(tmp_path):
    """Views stacked by elevation rectify one above the other: same accuracy as side by side."""
    poses = {k: turntable_pose(k % 4, 18, elev_deg=20 + 10 * (k // 4)) for k in range(16)}
    scene = render_turntable(tmp_path / "scene", n=16, seed=5, pose=lambda k, n: poses[k])
    out = tmp_path / "recon"
    res = reconstruct(scene / "images", out, ReconstructOptions(dense="none"))
    assert res.ok, res.reason
    cloud = densify(pycolmap.Reconstruction(str(out / "sparse")), scene / "images")
    assert cloud.n_vertical >= 3
    d = surface_distance(_to_object_frame(scene, out, cloud.xyz))
    assert len(d) > 20000 and np.median(d) < 0.8 and np.mean(d < 2.0) > 0.95


def test_masks_restrict_the_dense_points(model, tmp_path):
    scene, _, rec = model
    import cv2

    masks = tmp_path / "masks"
    masks.mkdir()
    for m in (scene / "masks").iterdir():
        cv2.imwrite(str(masks / m.name), np.zeros((240, 320), np.uint8))
    cloud = densify(rec, scene / "images", masks)
    assert len(cloud.xyz) == 0


def test_stereo_resolution_follows_the_object_not_the_frame(model):
    """A small object in a large frame keeps its pixels: the multi demo's toys span a
    quarter of their 960-pixel frames, and stereo at 640 across the frame doubled their
    error against the same toy filmed alone."""
    _, _, rec = model
    extent = object_extent_px(rec)
    assert 60 < extent < 320  # the box on its plate inside 320 x 240 images
    views = model_views(rec, 100)
    assert all(v.scale == pytest.approx(100 / extent) for v in views)
    assert views[0].size == (round(320 * 100 / extent), round(240 * 100 / extent))
    assert all(v.scale == 1.0 for v in model_views(rec, int(extent) + 1))


def test_pairs_respect_the_angle_window(model):
    _, _, rec = model
    opts = DensifyOptions(min_angle_deg=10.0, max_angle_deg=30.0)
    views = model_views(rec, opts.max_image_size)
    xyz, _, _, _ = points_arrays(rec)
    centre, _ = scene_centre_and_extent(xyz)
    pairs = select_pairs(views, centre, opts)
    assert pairs
    for i, j in pairs:
        a, b = views[i].centre - centre, views[j].centre - centre
        ang = np.degrees(np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b)))
        assert 10.0 <= ang <= 30.0  # 20 views around: 18 degrees apart


def test_statistical_outliers_drop_a_far_cluster():
    rng = np.random.default_rng(0)
    surface = rng.random((2000, 3)) * [1, 1, 0.01]
    far = rng.random((5, 3)) + 10
    keep = statistical_outliers(np.vstack([surface, far]), k=8, std_ratio=2.0)
    assert keep[:2000].mean() > 0.97 and not keep[2000:].any()


def test_cameras_table_round_trips(model, tmp_path):
    _, _, rec = model
    path = write_cameras_csv(camera_rows(rec), tmp_path / "cameras.csv")
    assert len(path.read_text().splitlines()) == rec.num_reg_images() + 1


def test_black_points_are_background():
    """Black is background: a point coloured like the matt-black turntable goes, a dark but
    coloured one stays, and 0 keeps everything."""
    xyz = np.arange(12.0).reshape(4, 3)
    rgb = np.array([[9, 9, 9], [20, 5, 5], [21, 0, 0], [200, 180, 90]], np.uint8)
    kept, kept_rgb = drop_dark_points(xyz, rgb, 20)
    assert kept.tolist() == xyz[2:].tolist() and kept_rgb.tolist() == rgb[2:].tolist()
    assert len(drop_dark_points(xyz, rgb, 0)[0]) == 4


def test_dense_cloud_has_no_black_points(model):
    scene, _, rec = model
    cloud = densify(rec, scene / "images", scene / "masks")
    assert len(cloud.xyz) and (cloud.rgb.max(axis=1) > DensifyOptions().dark_point_max).all()


def test_disparity_has_no_lag_down_the_image():
    """A plane whose disparity grows down the image (a turntable's roof seen from above): a
    matcher whose paths run one way down the image lags behind the gradient and places the
    roof too deep and the walls too close; the disparities must be unbiased."""
    import cv2

    from subscene.reconstruction.stereo import sgbm

    rng = np.random.default_rng(0)
    H, W = 240, 320
    tex = cv2.GaussianBlur((rng.random((H, W + 200)) * 255).astype(np.float32), (0, 0), 1.2)
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    truth = 20 + 0.2 * y
    left = np.clip(tex[:, 100:100 + W], 0, 255).astype(np.uint8)
    right = cv2.remap(tex, x + 100 + truth, y, cv2.INTER_LINEAR)
    right = np.clip(right, 0, 255).astype(np.uint8)
    est = sgbm(left, right, 0, 64, 5)
    inner = (slice(20, -20), slice(80, -20))
    ok = est[inner] > 0
    err = (est - truth)[inner][ok]
    assert ok.mean() > 0.9
    assert abs(err.mean()) < 0.04  # the three-way mode: -0.08 px


def test_projection_matches_opencv():
    import cv2

    from subscene.core.colmap_io import project_points

    rng = np.random.default_rng(2)
    xyz = rng.normal(size=(500, 3)) * 0.5 + [0, 0, 3]
    R, _ = cv2.Rodrigues(np.array([0.1, -0.2, 0.05]))
    t = np.array([0.1, 0.2, 0.3])
    K = np.array([[900.0, 0, 320], [0, 950, 240], [0, 0, 1]])
    for dist in (np.zeros(5), np.array([-0.04, 0.01, 0.001, -0.002, 0.003]),
                 np.array([-0.04, 0.01, 0.001, -0.002, 0.003, 0.01, 0.002, 0.001])):
        ref, _ = cv2.projectPoints(xyz, cv2.Rodrigues(R)[0], t, K, dist)
        uv, z = project_points(xyz, R, t, K, dist)
        assert np.abs(uv - ref[:, 0]).max() < 1e-6
        assert np.allclose(z, (xyz @ R.T + t)[:, 2])
    behind = project_points(np.array([[0.0, 0, -1]]), np.eye(3), np.zeros(3), K, np.zeros(5))[0]
    assert np.isnan(behind).all()


def test_a_point_counts_as_often_outside_in_five_views_or_a_quarter_of_a_small_model():
    """A correct model's point lands on background in a view now and then (the multi truck:
    17-24 % of the points in two views); wrong cameras put it there in every view they got
    wrong."""
    from subscene.reconstruction.outline import often_views

    assert [often_views(n) for n in (4, 8, 12, 20, 51, 200)] == [2, 2, 3, 5, 5, 5]
