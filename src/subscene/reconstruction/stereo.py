"""CPU densification of a sparse COLMAP model by rectified two-view stereo (no CUDA needed).

COLMAP's patch-match MVS needs CUDA. On CPU, :func:`densify` runs three phases:

1. **pair** (:func:`select_pairs`): each registered view with a neighbour at a useful
   baseline (angle seen from the scene centre near a target, many shared sparse points);
2. **match** (:func:`match_pairs`): rectify each pair with OpenCV from COLMAP's poses and
   intrinsics (undistorting at the same time), run semi-global matching with a left-right
   check inside the object's pixels, and triangulate: a point cloud and a depth map per pair.
   The disparity search range of a pair comes from the sparse points both views see, which
   keeps SGBM fast and free of gross mismatches;
3. **fuse** (:mod:`subscene.reconstruction.fusion`): multi-view depth agreement, carving
   against the outlines, a voxel average and an outlier filter.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from subscene.core.threads import thread_count
from subscene.reconstruction.fusion import (
    DepthMap,
    PairCloud,
    carve,
    consistent_points,
    drop_dark_points,
    fuse,
)
from subscene.reconstruction.options import DensifyOptions
from subscene.reconstruction.outline import ViewImages
from subscene.reconstruction.views import View, angle, model_views, scene_centre_and_extent

logger = logging.getLogger(__name__)


@dataclass
class DenseCloud:
    """The fused cloud and what each phase kept of it."""

    xyz: np.ndarray
    rgb: np.ndarray
    n_pairs: int
    n_raw: int
    seconds: float
    n_vertical: int = 0  # pairs rectified one above the other (matched on transposed images)
    n_consistent: int = 0  # points the depth maps agree on, before the outline check
    n_outside: int = 0  # of those, points the outline check dropped

    @classmethod
    def empty(cls, seconds: float = 0.0) -> DenseCloud:
        return cls(np.zeros((0, 3)), np.zeros((0, 3), np.uint8), 0, 0, seconds)



# --------------------------------------------------------------------------- phase 1: pair

def select_pairs(views: list[View], centre: np.ndarray, opts: DensifyOptions) -> list[tuple[int, int]]:
    """Each view with its best partner: angle near the target, many shared sparse points."""
    pairs: set[tuple[int, int]] = set()
    for i, vi in enumerate(views):
        best, best_score = None, np.inf
        for j, vj in enumerate(views):
            if i == j:
                continue
            ang = angle(vi.centre - centre, vj.centre - centre)
            if not opts.min_angle_deg <= ang <= opts.max_angle_deg:
                continue
            shared = len(vi.point_ids & vj.point_ids)
            if shared < 20:
                continue
            score = abs(ang - opts.target_angle_deg) / opts.target_angle_deg - 0.1 * np.log(shared)
            if score < best_score:
                best, best_score = j, score
        if best is not None:
            pairs.add((min(i, best), max(i, best)))
    return sorted(pairs)[: opts.max_pairs]


@dataclass
class _Sparse:
    """The sparse points by id, and the scene's centre and extent from them."""

    xyz: dict[int, np.ndarray]
    centre: np.ndarray
    extent: float

    @classmethod
    def of(cls, rec) -> _Sparse | None:
        xyz = {int(pid): np.asarray(p.xyz, dtype=np.float64) for pid, p in rec.points3D.items()}
        if len(xyz) < 10:
            return None
        centre, extent = scene_centre_and_extent(np.array(list(xyz.values())))
        return cls(xyz, centre, extent)



# --------------------------------------------------------------------------- phase 2: match

@dataclass
class _Rectified:
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    vertical: bool
    baseline: float  # in rectified pixels * SfM units: f * B


@dataclass
class _StereoPair:
    """Two views ready to match: the second sits at +x (or +y, ``vertical``) of the first."""

    left: View
    right: View
    rect: _Rectified
    dmin: int
    """smallest disparity searched"""
    num: int
    """disparities searched (a multiple of 16)"""


@dataclass
class _RectifiedImages:
    """A pair's images in matching orientation (transposed when the pair is vertical)."""

    gray_left: np.ndarray
    gray_right: np.ndarray
    valid_left: np.ndarray
    valid_right: np.ndarray
    colour_left: np.ndarray


@dataclass
class _Matches:
    """Left-image pixels (rows, cols in matching orientation) that passed the LR check."""

    rows: np.ndarray
    cols: np.ndarray
    disparity: np.ndarray
    shape: tuple[int, int]



def _rectify(a: View, b: View) -> _Rectified | None:
    R = b.R @ a.R.T
    T = b.t - R @ a.t
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(
        a.K, a.dist, b.K, b.dist, a.size, R, T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=1,
        newImageSize=a.size)
    vertical = abs(P2[1, 3]) > abs(P2[0, 3])
    shift = P2[1, 3] if vertical else P2[0, 3]
    if shift >= 0:
        # SGBM searches leftward only: the second camera must sit at +x (+y) of the first
        return None
    return _Rectified(R1, R2, P1, P2, vertical, float(-shift))


def _disparity_range(a: View, b: View, rect: _Rectified, xyz: dict[int, np.ndarray]
                     ) -> tuple[int, int] | None:
    shared = a.point_ids & b.point_ids
    if len(shared) < 10:
        return None
    X = np.array([xyz[p] for p in shared])
    Xr = (rect.R1 @ (a.R @ X.T + a.t[:, None])).T
    Xr = Xr[Xr[:, 2] > 0]
    if len(Xr) < 10:
        return None
    disp = rect.baseline / Xr[:, 2]  # d = f B / Z
    lo, hi = np.percentile(disp, [1, 99])
    margin = 0.15 * (hi - lo) + 8
    lo, hi = max(0.0, lo - margin), hi + margin
    num = int(np.ceil((hi - np.floor(lo)) / 16.0)) * 16
    return int(np.floor(lo)), min(max(num, 16), 512)


def _plan_pair(a: View, b: View, sparse: _Sparse) -> _StereoPair | None:
    """Order, rectification and disparity range of a selected pair; None if it cannot work."""
    left, right = a, b
    rect = _rectify(left, right)
    if rect is None:
        left, right = b, a
        rect = _rectify(left, right)
    if rect is None:
        return None
    drange = _disparity_range(left, right, rect, sparse.xyz)
    if drange is None:
        return None
    width = left.size[1] if rect.vertical else left.size[0]
    if drange[0] + drange[1] >= width:
        # Disparities beyond the image: poses of this pair are degenerate (tiny baseline or
        # points behind a camera); SGBM would try to allocate an absurd cost volume.
        logger.debug("CPU stereo: skipping pair %s-%s (disparity range %s)",
                     left.name, right.name, drange)
        return None
    return _StereoPair(left, right, rect, *drange)


def _rectify_images(pair: _StereoPair, images: ViewImages) -> _RectifiedImages:
    (img_a, val_a), (img_b, val_b) = images.get(pair.left), images.get(pair.right)
    a, b, rect = pair.left, pair.right, pair.rect
    w, h = a.size
    m1 = cv2.initUndistortRectifyMap(a.K, a.dist, rect.R1, rect.P1[:, :3], (w, h), cv2.CV_32FC1)
    m2 = cv2.initUndistortRectifyMap(b.K, b.dist, rect.R2, rect.P2[:, :3], (w, h), cv2.CV_32FC1)
    ra = cv2.remap(img_a, *m1, cv2.INTER_LINEAR)
    rb = cv2.remap(img_b, *m2, cv2.INTER_LINEAR)
    va = cv2.remap(val_a, *m1, cv2.INTER_NEAREST) > 0
    vb = cv2.remap(val_b, *m2, cv2.INTER_NEAREST) > 0
    ga = cv2.cvtColor(ra, cv2.COLOR_BGR2GRAY)
    gb = cv2.cvtColor(rb, cv2.COLOR_BGR2GRAY)
    if rect.vertical:
        ga, gb, va, vb = ga.T.copy(), gb.T.copy(), va.T.copy(), vb.T.copy()
        ra = np.ascontiguousarray(ra.transpose(1, 0, 2))
    return _RectifiedImages(ga, gb, va, vb, ra)


def sgbm(left: np.ndarray, right: np.ndarray, dmin: int, num: int, block: int) -> np.ndarray:
    """Disparities by semi-global matching over all eight path directions. The three-way
    mode's paths run down the image and not up, which drags each disparity towards the one
    above it: on the demo car (camera 25 degrees above) vertical faces came out 0.2 mm outside
    and the roof 0.13 mm inside the true surface. Eight paths remove both offsets; on 640 px
    images they cost no more time."""
    cn = 1
    sgbm = cv2.StereoSGBM_create(
        minDisparity=dmin, numDisparities=num, blockSize=block,
        P1=8 * cn * block * block, P2=32 * cn * block * block, disp12MaxDiff=-1,
        uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_HH)
    return sgbm.compute(left, right).astype(np.float32) / 16.0


def _match_lr(img: _RectifiedImages, pair: _StereoPair, opts: DensifyOptions) -> _Matches | None:
    """SGBM both ways; keep valid left pixels whose disparity the right image confirms."""
    dmin, num = pair.dmin, pair.num
    disp = sgbm(img.gray_left, img.gray_right, dmin, num, opts.block_size)
    # right-to-left disparities: match the mirrored images, mirror the result back
    disp_r = sgbm(img.gray_right[:, ::-1].copy(), img.gray_left[:, ::-1].copy(), dmin, num,
                   opts.block_size)[:, ::-1]
    H, W = disp.shape
    ys, xs = np.nonzero(img.valid_left & (disp >= max(dmin, 0.5)))
    d = disp[ys, xs]
    xr = np.rint(xs - d).astype(int)
    inside = (xr >= 0) & (xr < W)
    ys, xs, d, xr = ys[inside], xs[inside], d[inside], xr[inside]
    dr = disp_r[ys, xr]
    ok = img.valid_right[ys, xr] & (dr >= dmin) & (np.abs(dr - d) <= opts.max_lr_diff)
    if not ok.any():
        return None
    return _Matches(ys[ok], xs[ok], d[ok], (H, W))


def _triangulate(pair: _StereoPair, img: _RectifiedImages, m: _Matches) -> PairCloud:
    """Matched pixels -> world points (the model's frame), colours and the pair's depth map."""
    rect, a = pair.rect, pair.left
    P = rect.P1
    Z = rect.baseline / m.disparity  # Z = f B / d
    # rectified pixel (u along the baseline, v across it) -> rectified camera coordinates;
    # a vertical pair was matched transposed: image x is the row of the transposed array
    u_px, v_px = (m.rows, m.cols) if rect.vertical else (m.cols, m.rows)
    X = (u_px - P[0, 2]) / P[0, 0] * Z
    Y = (v_px - P[1, 2]) / P[1, 1] * Z
    Xr = np.stack([X, Y, Z], axis=1)
    R_rw = rect.R1 @ a.R  # rectified-cam1 from world
    t_rw = rect.R1 @ a.t
    world = (R_rw.T @ (Xr.T - t_rw[:, None])).T
    rgb = img.colour_left[m.rows, m.cols][:, ::-1]
    depth = np.zeros(m.shape, np.float32)
    depth[m.rows, m.cols] = Z
    if rect.vertical:
        depth = depth.T.copy()
    return PairCloud(world, rgb, DepthMap(R_rw, t_rw, P[:, :3].copy(), depth, a.centre),
                      rect.vertical)


def match_pairs(views: list[View], pairs: list[tuple[int, int]], images: ViewImages,
                 sparse: _Sparse, opts: DensifyOptions) -> list[PairCloud]:
    """Phase 2: one triangulated cloud per pair that rectifies and matches.

    OpenCV's eight-path SGBM runs on one core, so the pairs run on ``opts.threads`` threads
    (OpenCV lets go of the GIL); the clouds keep the order of ``pairs``."""
    def one(ij: tuple[int, int]) -> PairCloud | None:
        pair = _plan_pair(views[ij[0]], views[ij[1]], sparse)
        if pair is None:
            return None
        try:
            img = _rectify_images(pair, images)
            matches = _match_lr(img, pair, opts)
        except cv2.error as exc:
            logger.warning("CPU stereo: pair %s-%s failed (%s); skipped", pair.left.name,
                           pair.right.name, str(exc).strip().splitlines()[-1])
            return None
        return None if matches is None else _triangulate(pair, img, matches)

    with ThreadPoolExecutor(thread_count(opts.threads)) as pool:
        return [c for c in pool.map(one, pairs) if c is not None]



# --------------------------------------------------------------------------- all phases

@contextlib.contextmanager
def _opencv_threads(n: int) -> Iterator[None]:
    old = cv2.getNumThreads()
    if n > 0:
        cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(old)


def densify(rec, images: Path, masks: Path | None = None,
            options: DensifyOptions | None = None, occluders: Path | None = None
            ) -> DenseCloud:
    """Dense coloured points (world = the model's frame) from rectified stereo pairs.

    ``occluders``: the mask stage's occluders.png (static pixels inside the object's box)."""
    opts = options or DensifyOptions()
    t0 = time.perf_counter()
    sparse = _Sparse.of(rec)
    if sparse is None:
        return DenseCloud.empty()
    views = model_views(rec, opts.max_image_size)
    pairs = select_pairs(views, sparse.centre, opts)                       # phase 1
    logger.info("CPU stereo: %d pairs from %d views", len(pairs), len(views))
    source = ViewImages(images, masks, opts.cutout(), occluders)
    with _opencv_threads(thread_count(opts.threads)):
        clouds = match_pairs(views, pairs, source, sparse, opts)                  # phase 2
        if not clouds:
            return DenseCloud.empty(time.perf_counter() - t0)
        n_raw = sum(len(c.world) for c in clouds)
        n_vertical = sum(c.vertical for c in clouds)
        xyz, rgb = consistent_points(clouds, sparse.centre, opts)                 # phase 3
        n_consistent = len(xyz)
        xyz, rgb = carve(xyz, rgb, views, source, opts)
        n_outside = n_consistent - len(xyz)
    xyz, rgb = drop_dark_points(xyz, rgb, opts.dark_point_max)
    xyz, rgb = fuse(xyz, rgb, sparse.extent, opts)
    seconds = time.perf_counter() - t0
    logger.info("CPU stereo: %d raw -> %d fused points from %d pairs in %.1f s",
                n_raw, len(xyz), len(clouds), seconds)
    return DenseCloud(xyz, rgb, len(clouds), n_raw, seconds, n_vertical, n_consistent, n_outside)
