"""Phase 3 of CPU stereo: the pairs' points fused into one cloud.

Keep only points that the depth maps of other pairs confirm (multi-view depth agreement) and
that land inside the object's outline in every view (stereo fattens an object beyond its
edges; a view where a static occluder hides the spot does not count, see
:func:`~subscene.reconstruction.outline.occluded`), average them on a voxel grid that bounds
the output, and drop stragglers with a statistical outlier filter.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from subscene.core.threads import thread_count
from subscene.reconstruction.options import DensifyOptions
from subscene.reconstruction.outline import ViewImages, outline_misses
from subscene.reconstruction.views import View, angle

logger = logging.getLogger(__name__)


@dataclass
class DepthMap:
    """A pair's depth map in its rectified first camera: world -> pixel via K (R X + t)."""

    R: np.ndarray
    t: np.ndarray
    K: np.ndarray
    depth: np.ndarray  # float32, 0 = no data
    centre: np.ndarray


@dataclass
class PairCloud:
    """Triangulated world points and colours of one pair, and the depth map they make."""

    world: np.ndarray
    rgb: np.ndarray
    depth: DepthMap
    vertical: bool


def support(world: np.ndarray, dm: DepthMap, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the points the depth map sees at the same depth, and those points moved
    along the map's rays to the depth it measured (its estimate of the same surface)."""
    Xc = dm.R @ world.T + dm.t[:, None]
    z = Xc[2]
    front = z > 1e-9
    uv = dm.K @ Xc[:, front]
    u = np.rint(uv[0] / uv[2]).astype(int)
    v = np.rint(uv[1] / uv[2]).astype(int)
    H, W = dm.depth.shape
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    idx = np.flatnonzero(front)[inside]
    zm = dm.depth[v[inside], u[inside]]
    agree = (zm > 0) & (np.abs(zm - z[idx]) <= tol * zm)
    idx = idx[agree]
    moved = Xc[:, idx] * (zm[agree] / z[idx])
    return idx, (dm.R.T @ (moved - dm.t[:, None])).T


def consistent_points(clouds: list[PairCloud], centre: np.ndarray, opts: DensifyOptions
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Points that at least ``min_consistent`` depth maps (their own included) agree on, each
    at the mean of those maps' depths: one pair's error is correlated over its SGBM windows
    and survives the voxel average, while independent pairs average it out."""
    kept_xyz, kept_rgb = [], []
    for p, cloud in enumerate(clouds):
        # compare against the pairs that look from the most similar directions
        dirs = [angle(c.depth.centre - centre, cloud.depth.centre - centre) for c in clouds]
        order = [q for q in np.argsort(dirs) if q != p][: opts.check_pairs]
        count = np.ones(len(cloud.world), np.int32)
        total = cloud.world.copy()
        for q in order:
            idx, moved = support(cloud.world, clouds[q].depth, opts.depth_tolerance)
            count[idx] += 1
            total[idx] += moved
        keep = count >= opts.min_consistent
        kept_xyz.append(total[keep] / count[keep, None])
        kept_rgb.append(cloud.rgb[keep])
    return np.concatenate(kept_xyz), np.concatenate(kept_rgb)



def carve(xyz: np.ndarray, rgb: np.ndarray, views: list[View], images: ViewImages,
           opts: DensifyOptions) -> tuple[np.ndarray, np.ndarray]:
    """Drop points that land outside the object's outline in ``carve_views`` or more views
    (a silhouette check over every registered view, not only the pair's neighbours)."""
    if opts.carve_views == 0 or len(xyz) == 0:
        return xyz, rgb
    keep = outline_misses(xyz, views, images, opts.threads) < opts.carve_views
    logger.info("CPU stereo: outline check drops %d of %d points", int((~keep).sum()), len(xyz))
    return xyz[keep], rgb[keep]




def drop_dark_points(xyz: np.ndarray, rgb: np.ndarray, max_value: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The points whose brightest colour channel is above ``max_value`` (0: all of them)."""
    if max_value <= 0 or len(xyz) == 0:
        return xyz, rgb
    keep = np.asarray(rgb).max(axis=1) > max_value
    logger.info("CPU stereo: %d black points dropped of %d", int((~keep).sum()), len(xyz))
    return xyz[keep], rgb[keep]


def _voxel_mean(xyz: np.ndarray, rgb: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    keys = np.floor((xyz - xyz.min(axis=0)) / voxel).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    n = len(counts)
    out_xyz = np.zeros((n, 3))
    out_rgb = np.zeros((n, 3))
    np.add.at(out_xyz, inverse, xyz)
    np.add.at(out_rgb, inverse, rgb.astype(np.float64))
    return out_xyz / counts[:, None], np.clip(out_rgb / counts[:, None], 0, 255).astype(np.uint8)


def statistical_outliers(xyz: np.ndarray, k: int, std_ratio: float, workers: int = 1
                         ) -> np.ndarray:
    """Keep-mask: mean distance to the k nearest neighbours within mean + std_ratio * SD."""
    if len(xyz) <= k:
        return np.ones(len(xyz), bool)
    dist, _ = cKDTree(xyz).query(xyz, k=k + 1, workers=workers)
    mean_d = dist[:, 1:].mean(axis=1)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def fuse(xyz: np.ndarray, rgb: np.ndarray, extent: float, opts: DensifyOptions
          ) -> tuple[np.ndarray, np.ndarray]:
    """Voxel-grid average (bounds the output), then the statistical outlier filter."""
    if len(xyz) == 0:
        return xyz, rgb.astype(np.uint8)
    xyz, rgb = _voxel_mean(xyz, rgb, max(opts.voxel_fraction * extent, 1e-9))
    keep = statistical_outliers(xyz, opts.outlier_k, opts.outlier_std,
                                thread_count(opts.threads))
    return xyz[keep], rgb[keep]
