"""subscene.reconstruction.keypoints: which keypoints describe the cut of a cut-out view."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from subscene.core.errors import InputError
from subscene.reconstruction.keypoints import drop_cut_matches, keypoint_scales, near_cut


def _rows(xy_scale: list[tuple[float, float, float]]) -> np.ndarray:
    """COLMAP keypoint rows (x, y, a11, a12, a21, a22) of unrotated keypoints."""
    return np.array([[x, y, s, 0.0, 0.0, s] for x, y, s in xy_scale], np.float32)


def test_scales_come_from_the_affine_shape_or_the_scale_column():
    turned = np.array([[5, 5, 0.0, -3.0, 3.0, 0.0]], np.float32)  # scale 3, turned 90 degrees
    assert keypoint_scales(turned) == pytest.approx([3.0])
    assert keypoint_scales(np.array([[5, 5, 2.5, 0.3]], np.float32)) == pytest.approx([2.5])


def test_keypoints_within_two_of_their_scales_of_the_black_are_at_the_cut(tmp_path):
    img = np.full((100, 120, 3), 128, np.uint8)
    img[:, :40] = 0  # the cut: black left of x = 40
    img[:, 40:44] = (9, 10, 8)  # at the black threshold: still black
    cv2.imwrite(str(tmp_path / "v.png"), img)
    kp = _rows([
        (44 + 1.5 * 3, 50, 3),  # 1.5 scales from the black: the cut's edge response
        (44 + 2.5 * 3, 50, 3),  # 2.5 scales: the object's own
        (44 + 2.5 * 3, 50, 6),  # as far in pixels, but a coarser keypoint: 1.25 scales
        (20, 50, 2),  # on the black itself
        (118, 50, 5),  # at the image border, which is no cut
    ])
    assert near_cut(tmp_path / "v.png", kp, 2.0, 10).tolist() == [True, False, True, True,
                                                                   False]
    assert not near_cut(tmp_path / "v.png", kp, 0.5, 10)[[0, 1, 2, 4]].any()


def test_a_view_without_black_has_no_cut(tmp_path):
    cv2.imwrite(str(tmp_path / "v.png"), np.full((30, 30, 3), 200, np.uint8))
    assert not near_cut(tmp_path / "v.png", _rows([(1, 1, 8), (15, 15, 20)]), 2.0, 10).any()


def test_an_unreadable_view_is_named(tmp_path):
    (tmp_path / "v.png").write_bytes(b"not an image")
    with pytest.raises(InputError, match="v.png"):
        near_cut(tmp_path / "v.png", _rows([(1, 1, 1)]), 2.0, 10)


def _database_with_pairs(path, inliers: dict[tuple[int, int], np.ndarray]) -> None:
    """A feature database of three images with 10 keypoints each and the given verified
    pairs (image ids 1-3)."""
    import pycolmap

    db = pycolmap.Database.open(path)
    try:
        camera = pycolmap.Camera.create_from_model_name(1, "SIMPLE_RADIAL", 500.0, 100, 100)
        camera_id = db.write_camera(camera)
        for i in (1, 2, 3):
            image = pycolmap.Image(name=f"v{i}.png", camera_id=camera_id)
            image_id = db.write_image(image)
            assert image_id == i
            db.write_keypoints(image_id, _rows([(10.0 * k, 5.0, 2.0) for k in range(10)]))
        for (a, b), m in inliers.items():
            geometry = pycolmap.TwoViewGeometry()
            geometry.config = pycolmap.TwoViewGeometryConfiguration.CALIBRATED
            geometry.inlier_matches = m.astype(np.uint32)
            db.write_two_view_geometry(a, b, geometry)
    finally:
        db.close()


def _verified(path) -> dict[tuple[int, int], list[list[int]]]:
    import pycolmap

    db = pycolmap.Database.open(path)
    try:
        pair_ids, geometries = db.read_two_view_geometries()
        return {pycolmap.pair_id_to_image_pair(p): g.inlier_matches.tolist()
                for p, g in zip(pair_ids, geometries, strict=True) if len(g.inlier_matches)}
    finally:
        db.close()


def test_the_view_graph_loses_the_matches_at_the_cut_and_the_pairs_they_carried(tmp_path):
    db = tmp_path / "database.db"
    ten = np.column_stack([np.arange(10), np.arange(10)])
    _database_with_pairs(db, {(1, 2): ten, (1, 3): ten, (2, 3): ten[:4]})
    near = {1: np.zeros(10, bool), 2: np.zeros(10, bool), 3: np.zeros(10, bool)}
    near[1][[0, 1]] = True  # image 1's keypoints 0 and 1 lie at its cut
    near[3][[2, 3, 4, 5, 6, 7]] = True
    # (1, 2): two matches at the cut, 8 left; (1, 3): 8 at the cut, 2 left, under 3 inliers;
    # (2, 3): keypoints 2 and 3 of image 3 at the cut, 2 left
    assert drop_cut_matches(db, near, 3) == (2 + 8 + 2, 2)
    assert _verified(db) == {(1, 2): ten[2:].tolist()}
