"""Keypoints that do not show the object: those under a COLMAP mask, taken out of a feature
database before matching, and those that describe the cut, taken out of a model's tracks
(incremental mapping) or of the view graph before mapping (global mapping).

A cut-out view shows the object on black, and a static occluder in front of it is black too.
SIFT finds blobs along that cut: a keypoint about 1.5 of its scales from the black edge sits
on the outline's curve, and its window holds mostly the cut. The outline of a turning object
slides over its surface from view to view, and an occluder's edge stays put in the image, so
such matches connect pixels that are not one point of the object. On the demo's multi truck
(cut-out views, pillar in front) 42 % of the verified matches whose keypoints lie 1-2 scales
from the cut break the true geometry by over 3 px, against 1-2 % farther in (single truck:
13 % and under 1 %). With them in its tracks, bundle adjustment settled on a focal length 5 %
short (1819 px for 1920) and a cloud 0.46 mm off the mesh; adjusted again without them, on
1957 px, poses at 0.36 degrees (from 0.67) and 0.30 mm.

Incremental mapping loses them after mapping, not before matching: the matches still tie
the views together. Taken out of the feature database, they took a quarter of the multi
truck's keypoints with them, and incremental mapping split its 51 views into models of 18-21.
Global mapping estimates every relative pose and rotation from the view graph at once, before
any model exists to check them, so their verified matches leave GLOMAP's view graph first
(23 % of the multi truck's inliers, and 33 of its 255 verified pairs): with them GLOMAP found
no model of its views or a wrong one with every seed (47 views 12-72 degrees off, a cloud
1.28 mm from the mesh); without them it registers 46-48 of the 51 and its cloud lies
0.30-0.31 mm from the mesh. On the single objects' views the clouds moved by under 0.01 mm.

Only a painted cut counts. Under a COLMAP mask the image is whole, and the keypoints at the
mask's edge are the scene's own (taking them out of the multi truck's masked_colmap model
made its cloud worse, 0.30 -> 0.41 mm).
"""

from __future__ import annotations

import contextlib
import sqlite3
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from subscene.core.errors import InputError


def _filter(db: Path, keep: Callable[[str, np.ndarray], np.ndarray]) -> tuple[int, int]:
    """Keep, for every image of ``db``, the keypoints (and descriptors) ``keep(name,
    keypoints)`` marks -> (kept, total)."""
    kept = total = 0
    with contextlib.closing(sqlite3.connect(db)) as con:
        rows = con.execute("SELECT i.image_id, i.name, k.rows, k.cols, k.data, d.rows, d.data"
                           " FROM images i JOIN keypoints k USING (image_id)"
                           " JOIN descriptors d USING (image_id)").fetchall()
        for image_id, name, k_rows, k_cols, k_data, d_rows, d_data in rows:
            if k_rows != d_rows:
                raise RuntimeError(f"{db}: image {name} has {k_rows} keypoints but "
                                   f"{d_rows} descriptors")
            if k_rows == 0:
                continue
            kp = np.frombuffer(k_data, np.float32).reshape(k_rows, k_cols)
            # bytes per descriptor row, whatever the descriptor type
            desc = np.frombuffer(d_data, np.uint8).reshape(d_rows, -1)
            mask = keep(name, kp)
            kept += int(mask.sum())
            total += k_rows
            if mask.all():
                continue
            con.execute("UPDATE keypoints SET rows = ?, data = ? WHERE image_id = ?",
                        (int(mask.sum()), np.ascontiguousarray(kp[mask]).tobytes(), image_id))
            con.execute("UPDATE descriptors SET rows = ?, data = ? WHERE image_id = ?",
                        (int(mask.sum()), np.ascontiguousarray(desc[mask]).tobytes(),
                         image_id))
        con.commit()
    return kept, total


def _read_mask(masks: Path, name: str) -> np.ndarray:
    path = masks / f"{name}.png"
    mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise InputError(f"cannot read mask {path} for image {name}")
    return mask


def _pixels(kp: np.ndarray, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each keypoint's pixel as COLMAP looks it up (truncated coordinates) -> (x, y, whether
    it lies on the image)."""
    x = np.floor(kp[:, 0]).astype(np.int64)
    y = np.floor(kp[:, 1]).astype(np.int64)
    h, w = shape[:2]
    return x, y, (x >= 0) & (x < w) & (y >= 0) & (y < h)


def apply_masks(db: Path, masks: Path) -> tuple[int, int]:
    """Drop the keypoints (and their descriptors) of every image of ``db`` that lie where its
    mask ``masks/<image>.png`` is 0 -> (kept, total).

    COLMAP's extractor does the same after detection: it looks the keypoint up at its
    truncated pixel coordinates and drops it where the mask is 0 or off the image, so this
    gives the keypoints a masked extraction gives, in the same order.
    """
    def keep(name: str, kp: np.ndarray) -> np.ndarray:
        mask = _read_mask(masks, name)
        x, y, inside = _pixels(kp, mask.shape)
        out = np.zeros(len(kp), bool)
        out[inside] = mask[y[inside], x[inside]] > 0
        return out

    return _filter(db, keep)


def keypoint_scales(kp: np.ndarray) -> np.ndarray:
    """SIFT scale in pixels of COLMAP keypoint rows: (x, y, a11, a12, a21, a22) hold the
    affine shape, whose determinant is the squared scale; (x, y, scale, orientation) the
    scale itself."""
    if kp.shape[1] >= 6:
        return np.sqrt(np.abs(kp[:, 2] * kp[:, 5] - kp[:, 3] * kp[:, 4]))
    if kp.shape[1] >= 3:
        return np.abs(kp[:, 2])
    return np.ones(len(kp), np.float32)


def near_cut(image: Path, kp: np.ndarray, margin: float, black_threshold: int) -> np.ndarray:
    """Which of the keypoints ``kp`` of ``image`` lie closer than ``margin`` of their own
    scales to the cut: pixels whose brightest channel is at or below ``black_threshold``.
    The image border is no cut. See the module's docstring."""
    img = cv2.imread(str(image), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"cannot read image {image} to find its cut-out outline")
    shown = img.max(axis=2) > black_threshold
    near = np.zeros(len(kp), bool)
    if shown.all():
        return near
    distance = cv2.distanceTransform(shown.astype(np.uint8), cv2.DIST_L2, 5)
    x, y, inside = _pixels(kp, shown.shape)
    near[inside] = distance[y[inside], x[inside]] < margin * keypoint_scales(kp[inside])
    return near


def cut_keypoints(db: Path, images: Path, margin: float, black_threshold: int
                  ) -> dict[int, np.ndarray]:
    """:func:`near_cut` for every image of ``db`` -> {image id: which keypoints}. The same
    for every model mapped from ``db``."""
    import pycolmap

    database = pycolmap.Database.open(db)
    try:
        return {image.image_id: near_cut(images / image.name,
                                         database.read_keypoints(image.image_id), margin,
                                         black_threshold)
                for image in database.read_all_images()}
    finally:
        database.close()


def drop_cut_observations(model: Any, near: dict[int, np.ndarray]) -> tuple[int, int]:
    """Take the observations of the keypoints ``near`` marks (:func:`cut_keypoints` of the
    model's database) out of its tracks, and the points left with fewer than two ->
    (observations, points) removed. The caller adjusts the model again."""
    observations = points = 0
    for point_id in list(model.points3D.keys()):
        seen = [(e.image_id, e.point2D_idx) for e in model.points3D[point_id].track.elements]
        cut = [(i, k) for i, k in seen if near[i][k]]
        if not cut:
            continue
        observations += len(cut)
        if len(seen) - len(cut) < 2:
            model.delete_point3D(point_id)
            points += 1
        else:
            for image_id, idx in cut:
                model.delete_observation(image_id, idx)
    return observations, points


def drop_cut_matches(db: Path, near: dict[int, np.ndarray], min_inliers: int) -> tuple[int, int]:
    """Take the verified matches of the keypoints ``near`` marks (:func:`cut_keypoints` of
    ``db``) out of the two-view geometries of ``db``; a pair left with fewer than
    ``min_inliers`` loses its geometry, as verification would have judged it -> (matches,
    pairs) removed. The relative poses stay as verified: GLOMAP estimates them again from the
    inliers that are left."""
    import pycolmap

    matches = pairs = 0
    database = pycolmap.Database.open(db)
    try:
        pair_ids, geometries = database.read_two_view_geometries()
        for pair_id, geometry in zip(pair_ids, geometries, strict=True):
            inliers = geometry.inlier_matches
            if len(inliers) == 0:
                continue
            id1, id2 = pycolmap.pair_id_to_image_pair(pair_id)
            keep = ~(near[id1][inliers[:, 0]] | near[id2][inliers[:, 1]])
            if keep.all():
                continue
            matches += int(np.count_nonzero(~keep))
            if np.count_nonzero(keep) < min_inliers:
                database.delete_two_view_geometry(id1, id2)
                pairs += 1
                continue
            geometry.inlier_matches = inliers[keep]
            database.update_two_view_geometry(id1, id2, geometry)
    finally:
        database.close()
    return matches, pairs
