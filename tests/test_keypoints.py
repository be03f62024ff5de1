"""subscene.reconstruction.keypoints: which keypoints describe the cut of a cut-out view."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from subscene.core.errors import InputError
from subscene.reconstruction.keypoints import keypoint_scales, near_cut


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
