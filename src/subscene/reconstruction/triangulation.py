"""Triangulating a measured point from its pixels in several registered views.

Each pixel is undistorted with its image's camera; RANSAC over view pairs rejects outlier
clicks, linear (DLT) triangulation from the inliers gives a start, and Gauss-Newton on the
pixel reprojection error refines it. Pixels here follow COLMAP's convention (centre of the
top-left pixel at (0.5, 0.5)).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from subscene.core.errors import InputError


class TriangulationSettings(Protocol):
    """What triangulation reads of the scale options (``ScaleOptions`` has them all)."""

    @property
    def min_views(self) -> int: ...
    @property
    def ransac_px(self) -> float: ...
    @property
    def max_hypotheses(self) -> int: ...
    @property
    def min_angle_deg(self) -> float: ...


@dataclass
class View:
    """One registered image of a COLMAP model."""

    name: str
    cam_from_world: np.ndarray  # 3x4
    camera: object  # pycolmap.Camera
    camera_id: int
    centre: np.ndarray


def load_views(sparse_dir: Path) -> dict[str, View]:
    """Registered images of a COLMAP model, by image name."""
    import pycolmap

    sparse_dir = Path(sparse_dir)
    if not (sparse_dir / "images.bin").is_file() and not (sparse_dir / "images.txt").is_file():
        raise InputError(f"{sparse_dir}: not a COLMAP model (no images.bin/images.txt); pass the "
                         "reconstruction's sparse/ folder")
    rec = pycolmap.Reconstruction(str(sparse_dir))
    views = {}
    for im in rec.images.values():
        if not im.has_pose:
            continue
        m = np.asarray(im.cam_from_world().matrix(), dtype=np.float64)
        views[im.name] = View(im.name, m, rec.cameras[im.camera_id], int(im.camera_id),
                              np.asarray(im.projection_center(), dtype=np.float64))
    return views


def _dlt(rays: np.ndarray, mats: np.ndarray) -> np.ndarray:
    """Linear triangulation from normalised image points (n, 2) and [R|t] matrices (n, 3, 4)."""
    a = np.concatenate([rays[:, 0:1] * mats[:, 2] - mats[:, 0], rays[:, 1:2] * mats[:, 2] - mats[:, 1]])
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    _, _, vt = np.linalg.svd(a)
    x = vt[-1]
    return x[:3] / x[3] if abs(x[3]) > 1e-15 else np.full(3, np.nan)


def _reproject(x: np.ndarray, views: list[View]) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (n, 2) of world point x in each view and its depth in each."""
    mats = np.stack([v.cam_from_world for v in views])
    pc = mats[:, :, :3] @ x + mats[:, :, 3]
    px = np.empty((len(views), 2))
    ids = np.array([v.camera_id for v in views])
    for cid in np.unique(ids):
        idx = np.flatnonzero(ids == cid)
        px[idx] = np.asarray(views[idx[0]].camera.img_from_cam(pc[idx], check_cheirality=False))
    return px, pc[:, 2]


def triangulate(pixels: np.ndarray, views: list[View], o: TriangulationSettings) -> dict:
    """Robustly triangulate one point seen at ``pixels`` (COLMAP convention) in ``views``."""
    from scipy.optimize import least_squares

    n = len(views)
    if n < o.min_views:
        return {"ok": False, "reason": f"seen in {n} registered image(s), need {o.min_views}"}
    rays = np.stack([np.asarray(v.camera.cam_from_img(p[None, :]))[0] for v, p in zip(views, pixels, strict=True)])
    mats = np.stack([v.cam_from_world for v in views])
    best_in, best_err = None, np.inf
    combos = list(itertools.combinations(range(n), 2))
    if len(combos) > o.max_hypotheses:
        pick = np.random.default_rng(0).choice(len(combos), o.max_hypotheses, replace=False)
        combos = [combos[k] for k in np.sort(pick)]
    for i, j in combos:
        x = _dlt(rays[[i, j]], mats[[i, j]])
        if not np.isfinite(x).all():
            continue
        px, depth = _reproject(x, views)
        err = np.linalg.norm(px - pixels, axis=1)
        inl = (err < o.ransac_px) & (depth > 0)
        score = err[inl].sum() if inl.any() else np.inf
        if best_in is None or inl.sum() > best_in.sum() or (inl.sum() == best_in.sum() and score < best_err):
            best_in, best_err = inl, score
    if best_in is None or best_in.sum() < o.min_views:
        return {"ok": False, "reason": f"no {o.min_views} of {n} views agree within {o.ransac_px} px"}
    idx = np.flatnonzero(best_in)
    sel = [views[k] for k in idx]
    x0 = _dlt(rays[idx], mats[idx])

    def resid(x: np.ndarray) -> np.ndarray:
        return (_reproject(x, sel)[0] - pixels[idx]).ravel()

    x = least_squares(resid, x0, method="lm").x if len(idx) >= 2 else x0
    px, depth = _reproject(x, sel)
    err = np.linalg.norm(px - pixels[idx], axis=1)
    dirs = np.stack([v.centre for v in sel]) - x
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    angle = float(np.degrees(np.arccos(np.clip((dirs @ dirs.T).min(), -1, 1))))
    if angle < o.min_angle_deg:
        return {"ok": False, "reason": f"triangulation angle {angle:.2f} deg < {o.min_angle_deg}"}
    if (depth <= 0).any():
        return {"ok": False, "reason": "triangulated point is behind a camera"}
    return {"ok": True, "xyz": x, "n_views": int(len(idx)), "n_obs": n,
            "reproj_px": float(np.sqrt((err**2).mean())), "angle_deg": angle}
