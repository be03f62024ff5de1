"""The registered views of a sparse model, at the resolution CPU stereo and the outline check
read them (the object's size, not the frame's, sets it)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from subscene.core.colmap_io import opencv_camera


@dataclass
class View:
    image_id: int
    name: str
    R: np.ndarray  # cam_from_world rotation
    t: np.ndarray
    centre: np.ndarray
    K: np.ndarray  # OpenCV pixel convention, at stereo resolution
    dist: np.ndarray
    size: tuple[int, int]  # (w, h) at stereo resolution
    scale: float
    point_ids: set[int]


def object_extent_px(rec) -> float:
    """Longest side of the box the sparse points span in any registered view (pixels)."""
    extent = 0.0
    for image_id in rec.reg_image_ids():
        xy = np.array([p.xy for p in rec.images[image_id].points2D if p.has_point3D()])
        if len(xy) >= 2:
            extent = max(extent, float(np.ptp(xy, axis=0).max()))
    return extent


def model_views(rec, max_size: int) -> list[View]:
    """The registered views by name, their intrinsics scaled so that the object spans at most
    ``max_size`` pixels."""
    views = []
    # One scale for every view: the object's size, not the frame's, sets the stereo
    # resolution (the multi demo's toys span a quarter of their 960-pixel frames).
    extent = object_extent_px(rec)
    for image_id in rec.reg_image_ids():
        im = rec.images[image_id]
        cam = opencv_camera(rec.cameras[im.camera_id])
        pose = im.cam_from_world()
        R = np.asarray(pose.rotation.matrix(), dtype=np.float64)
        t = np.asarray(pose.translation, dtype=np.float64)
        scale = min(1.0, max_size / (extent or max(cam.width, cam.height)))
        K = cam.K.copy()
        if scale < 1.0:
            # pixel centres at integers: x' = s (x + 0.5) - 0.5
            K[0, 0] *= scale
            K[1, 1] *= scale
            K[0, 2] = scale * (K[0, 2] + 0.5) - 0.5
            K[1, 2] = scale * (K[1, 2] + 0.5) - 0.5
        size = (round(cam.width * scale), round(cam.height * scale))
        pids = {int(p.point3D_id) for p in im.points2D if p.has_point3D()}
        views.append(View(image_id, im.name, R, t, -R.T @ t, K, cam.dist, size, scale, pids))
    views.sort(key=lambda v: v.name)
    return views


def scene_centre_and_extent(xyz: np.ndarray) -> tuple[np.ndarray, float]:
    lo, hi = np.percentile(xyz, [2, 98], axis=0)
    return np.median(xyz, axis=0), float(np.linalg.norm(hi - lo))


def angle(a: np.ndarray, b: np.ndarray) -> float:
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-12))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
