"""CPU densification of a sparse COLMAP model by rectified two-view stereo (no CUDA needed).

COLMAP's patch-match MVS needs CUDA. On CPU, :func:`densify` runs three phases:

1. **pair** (:func:`select_pairs`): each registered view with a neighbour at a useful
   baseline (angle seen from the scene centre near a target, many shared sparse points);
2. **match** (:func:`_match_pairs`): rectify each pair with OpenCV from COLMAP's poses and
   intrinsics (undistorting at the same time), run semi-global matching with a left-right
   check inside the object's pixels, and triangulate: a point cloud and a depth map per pair.
   The disparity search range of a pair comes from the sparse points both views see, which
   keeps SGBM fast and free of gross mismatches;
3. **fuse** (:func:`_consistent_points`, :func:`_carve`, :func:`_fuse`): keep only points
   that the depth maps of other pairs confirm (multi-view depth agreement) and that land
   inside the object's outline in every view (stereo fattens an object beyond its edges;
   a view where a static occluder hides the spot does not count, see :func:`occluded`),
   average them on a voxel grid that bounds the output, and drop stragglers with a
   statistical outlier filter.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree

from subscene.core.colmap_io import opencv_camera, project_points
from subscene.core.errors import ConfigError, InputError
from subscene.core.options import opt, validate
from subscene.core.threads import thread_count

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class DensifyOptions:
    """CPU stereo densification settings."""

    max_image_size: int = opt(640, min=16, flag="--max-size")
    """longest side of the object for stereo matching: the box its sparse points span in the
    view where it is largest (downscaled beyond, for speed; a small object in a large frame,
    like each toy of the multi demo, is matched at full resolution)"""
    min_angle_deg: float = opt(4.0, min=0.0)
    """smallest angle between the two views of a pair, seen from the scene centre"""
    max_angle_deg: float = opt(25.0, gt=0.0)
    """largest angle between the two views of a pair"""
    target_angle_deg: float = opt(10.0, gt=0.0)
    """preferred pair angle: wider is more precise, narrower matches more pixels"""
    block_size: int = opt(5, min=1)
    """SGBM window size (odd)"""
    max_lr_diff: float = opt(1.0, min=0.0)
    """left-right consistency: largest disagreement in pixels"""
    black_threshold: int = opt(10, min=0, max=255)
    """pixels whose channels are all at or below this are masked background (ignored)"""
    mask_erode_px: int = opt(2, min=0)
    """shrink the valid region so windows at the object's outline do not straddle the black"""
    occluder_margin_px: int = opt(6, min=0)
    """with occluders (the mask stage's occluders.png), also leave out of stereo the pixels
    this close to a static occluder: a cut at a pillar stands still while the object turns
    behind it, and windows that straddle it match the cut, not the object"""
    min_consistent: int = opt(2, min=1)
    """depth maps (the pair's own included) that must agree on a point to keep it"""
    depth_tolerance: float = opt(0.01, gt=0.0)
    """relative depth agreement for the multi-view check"""
    check_pairs: int = opt(8, min=0)
    """other pairs (nearest by viewing direction) a point is checked against"""
    voxel_fraction: float = opt(0.0015, gt=0.0)
    """voxel size as a fraction of the scene's extent (sparse points, 2-98 percentiles)"""
    outlier_k: int = opt(16, min=1)
    """statistical outlier filter: neighbours of each fused point"""
    outlier_std: float = opt(2.0, gt=0.0)
    """statistical outlier filter: keep mean neighbour distances within mean + this x SD"""
    max_pairs: int = opt(200, min=1)
    """most stereo pairs matched"""
    dark_point_max: int = opt(20, min=0, max=255)
    """drop points whose colour's brightest channel is at or below this: black is background
    here, and stereo on a matt-black turntable (rendered at 9 +- 2, half of it above
    black_threshold) gives a slab of noise that was 16 % of the demo airplane's masked
    cloud; 0: keep every colour"""
    carve_views: int = opt(1, min=0)
    """drop a point that lands on masked-out pixels (black, or outside the COLMAP mask) of at
    least this many views: stereo fattens an object beyond its outline, and every other view
    of that spot sees the background; 0: keep every point"""
    carve_margin_px: int = opt(1, min=0)
    """outline tolerance of the carving (pixels at stereo resolution): one pixel for pose
    error; stereo's flaps past an edge reach about two (demo car at 2: 74.4 x 30.4 mm for
    73 x 29, at 1: 74.3 x 30.3, at 0: 74.1 x 30.0 but 12 % of the points gone)"""
    threads: int = opt(-1, min=-1, cli=False)
    """OpenCV and KD-tree threads (-1: all cores); reconstruct passes its own --threads"""

    def __post_init__(self) -> None:
        validate(self, "densify")
        if self.block_size % 2 == 0:
            raise ConfigError(f"densify block_size (--dense-block-size): {self.block_size} is "
                              "even; SGBM needs an odd window")


@dataclass
class DenseCloud:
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


# --------------------------------------------------------------------------- the model's views

@dataclass
class _View:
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


@dataclass
class _DepthMap:
    """A pair's depth map in its rectified first camera: world -> pixel via K (R X + t)."""

    R: np.ndarray
    t: np.ndarray
    K: np.ndarray
    depth: np.ndarray  # float32, 0 = no data
    centre: np.ndarray


def object_extent_px(rec) -> float:
    """Longest side of the box the sparse points span in any registered view (pixels)."""
    extent = 0.0
    for image_id in rec.reg_image_ids():
        xy = np.array([p.xy for p in rec.images[image_id].points2D if p.has_point3D()])
        if len(xy) >= 2:
            extent = max(extent, float(np.ptp(xy, axis=0).max()))
    return extent


def _views(rec, max_size: int) -> list[_View]:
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
        views.append(_View(image_id, im.name, R, t, -R.T @ t, K, cam.dist, size, scale, pids))
    views.sort(key=lambda v: v.name)
    return views


def _scene_centre_and_extent(xyz: np.ndarray) -> tuple[np.ndarray, float]:
    lo, hi = np.percentile(xyz, [2, 98], axis=0)
    return np.median(xyz, axis=0), float(np.linalg.norm(hi - lo))


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-12))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


# --------------------------------------------------------------------------- phase 1: pair

def select_pairs(views: list[_View], centre: np.ndarray, opts: DensifyOptions) -> list[tuple[int, int]]:
    """Each view with its best partner: angle near the target, many shared sparse points."""
    pairs: set[tuple[int, int]] = set()
    for i, vi in enumerate(views):
        best, best_score = None, np.inf
        for j, vj in enumerate(views):
            if i == j:
                continue
            ang = _angle(vi.centre - centre, vj.centre - centre)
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
        centre, extent = _scene_centre_and_extent(np.array(list(xyz.values())))
        return cls(xyz, centre, extent)


# --------------------------------------------------------------------------- images

class _Images:
    """Each view's image at stereo resolution and its valid-pixel mask, read once."""

    def __init__(self, images: Path, masks: Path | None, opts: DensifyOptions,
                 occluders: Path | None = None) -> None:
        self.images, self.masks, self.opts = images, masks, opts
        self._cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._carved: dict[str, np.ndarray] = {}
        self._lock = threading.Lock()  # stereo pairs run on several threads
        self._occluders: np.ndarray | None = None
        if occluders is not None:
            occ = cv2.imread(str(occluders), cv2.IMREAD_GRAYSCALE)
            if occ is None:
                raise InputError(f"cannot read the occluder image {occluders}; it is written "
                                 "by `subscene mask` next to images/ (mask it again)")
            self._occluders = occ > 0

    def get(self, view: _View) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            hit = self._cache.get(view.name)
        if hit is None:
            # decoded outside the lock, so that pairs of other images need not wait; two
            # threads loading one image get the same arrays and keep the first
            img = _load(self.images / view.name, view)
            valid = _valid_mask(img, self._mask(view), view, self.opts)
            margin = self.opts.occluder_margin_px
            if self._occluders is not None and margin > 0:
                near = cv2.dilate(self._occluders_at(view).astype(np.uint8),
                                  np.ones((2 * margin + 1, 2 * margin + 1), np.uint8))
                valid[near > 0] = 0
            loaded = (img, valid)
            with self._lock:
                hit = self._cache.setdefault(view.name, loaded)
        return hit

    def outline(self, view: _View) -> np.ndarray:
        """Pixels that may hold the object: not black, inside the COLMAP mask, widened by
        ``carve_margin_px`` (no erosion: this bounds points, it does not feed SGBM)."""
        img = self.get(view)[0]
        loose = replace(self.opts, mask_erode_px=0)
        valid = _valid_mask(img, self._mask(view), view, loose)
        if self.opts.carve_margin_px > 0:
            k = 2 * self.opts.carve_margin_px + 1
            valid = cv2.dilate(valid, np.ones((k, k), np.uint8))
        return valid > 0

    def carved(self, view: _View) -> np.ndarray:
        """Pixels that show background: outside the outline and not hidden by an occluder.
        Kept per view: :func:`outline_check` asks for each view twice."""
        with self._lock:
            hit = self._carved.get(view.name)
        if hit is not None:
            return hit
        outline = self.outline(view)
        if self._occluders is None:
            background = ~outline
        else:
            background = ~outline & ~occluded(outline, self._occluders_at(view))
        with self._lock:
            return self._carved.setdefault(view.name, background)

    def _occluders_at(self, view: _View) -> np.ndarray:
        """The occluder pixels at the view's stereo resolution."""
        assert self._occluders is not None
        occ = self._occluders
        if occ.shape[::-1] != view.size:
            occ = cv2.resize(occ.astype(np.uint8), view.size,
                             interpolation=cv2.INTER_NEAREST) > 0
        return occ

    def _mask(self, view: _View) -> Path | None:
        return self.masks / f"{view.name}.png" if self.masks is not None else None


def occluded(outline: np.ndarray, occluders: np.ndarray) -> np.ndarray:
    """Occluder pixels lying between the object's pixels of their row or of their column.

    ``occluders`` marks the static pixels the object's box always covers: a pillar in front
    of the object, but also plain background next to it. Only where the object shows on
    both sides of such a pixel can it be hiding the object; beside the object it is the
    background that carving must see (stereo's flaps past the silhouette land there).
    """
    def between(axis: int) -> np.ndarray:
        n = outline.shape[axis]
        idx = np.arange(n).reshape((-1, 1) if axis == 0 else (1, -1))
        first = np.where(outline.any(axis=axis, keepdims=True),
                         np.argmax(outline, axis=axis, keepdims=True), n)
        last = n - 1 - np.argmax(np.flip(outline, axis=axis), axis=axis, keepdims=True)
        return (idx > first) & (idx < last)

    return occluders & ~outline & (between(1) | between(0))


def _load(path: Path, view: _View) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"cannot read image {path} for densification")
    if view.scale < 1.0:
        img = cv2.resize(img, view.size, interpolation=cv2.INTER_AREA)
    return img


def _valid_mask(img: np.ndarray, mask_path: Path | None, view: _View,
                opts: DensifyOptions) -> np.ndarray:
    valid = img.max(axis=2) > opts.black_threshold
    if mask_path is not None and mask_path.is_file():
        m = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
        if m is not None:
            if m.shape[::-1] != view.size:
                m = cv2.resize(m, view.size, interpolation=cv2.INTER_NEAREST)
            valid &= m > 0
    valid = valid.astype(np.uint8)
    if opts.mask_erode_px > 0:
        k = 2 * opts.mask_erode_px + 1
        valid = cv2.erode(valid, np.ones((k, k), np.uint8))
    return valid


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

    left: _View
    right: _View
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


@dataclass
class _PairCloud:
    """Triangulated world points and colours of one pair, and the depth map they make."""

    world: np.ndarray
    rgb: np.ndarray
    depth: _DepthMap
    vertical: bool


def _rectify(a: _View, b: _View) -> _Rectified | None:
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


def _disparity_range(a: _View, b: _View, rect: _Rectified, xyz: dict[int, np.ndarray]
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


def _plan_pair(a: _View, b: _View, sparse: _Sparse) -> _StereoPair | None:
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


def _rectify_images(pair: _StereoPair, images: _Images) -> _RectifiedImages:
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


def _sgbm(left: np.ndarray, right: np.ndarray, dmin: int, num: int, block: int) -> np.ndarray:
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
    disp = _sgbm(img.gray_left, img.gray_right, dmin, num, opts.block_size)
    # right-to-left disparities: match the mirrored images, mirror the result back
    disp_r = _sgbm(img.gray_right[:, ::-1].copy(), img.gray_left[:, ::-1].copy(), dmin, num,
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


def _triangulate(pair: _StereoPair, img: _RectifiedImages, m: _Matches) -> _PairCloud:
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
    return _PairCloud(world, rgb, _DepthMap(R_rw, t_rw, P[:, :3].copy(), depth, a.centre),
                      rect.vertical)


def _match_pairs(views: list[_View], pairs: list[tuple[int, int]], images: _Images,
                 sparse: _Sparse, opts: DensifyOptions) -> list[_PairCloud]:
    """Phase 2: one triangulated cloud per pair that rectifies and matches.

    OpenCV's eight-path SGBM runs on one core, so the pairs run on ``opts.threads`` threads
    (OpenCV lets go of the GIL); the clouds keep the order of ``pairs``."""
    def one(ij: tuple[int, int]) -> _PairCloud | None:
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


# --------------------------------------------------------------------------- phase 3: fuse

def _support(world: np.ndarray, dm: _DepthMap, tol: float) -> tuple[np.ndarray, np.ndarray]:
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


def _consistent_points(clouds: list[_PairCloud], centre: np.ndarray, opts: DensifyOptions
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Points that at least ``min_consistent`` depth maps (their own included) agree on, each
    at the mean of those maps' depths: one pair's error is correlated over its SGBM windows
    and survives the voxel average, while independent pairs average it out."""
    kept_xyz, kept_rgb = [], []
    for p, cloud in enumerate(clouds):
        # compare against the pairs that look from the most similar directions
        dirs = [_angle(c.depth.centre - centre, cloud.depth.centre - centre) for c in clouds]
        order = [q for q in np.argsort(dirs) if q != p][: opts.check_pairs]
        count = np.ones(len(cloud.world), np.int32)
        total = cloud.world.copy()
        for q in order:
            idx, moved = _support(cloud.world, clouds[q].depth, opts.depth_tolerance)
            count[idx] += 1
            total[idx] += moved
        keep = count >= opts.min_consistent
        kept_xyz.append(total[keep] / count[keep, None])
        kept_rgb.append(cloud.rgb[keep])
    return np.concatenate(kept_xyz), np.concatenate(kept_rgb)


def _missed_by_view(xyz: np.ndarray, views: list[_View], images: _Images, threads: int
                    ) -> list[tuple[np.ndarray, int]]:
    """For each view, the indices of the points that land on background in it, and how many
    points land in its frame in front of it."""
    def missed(v: _View) -> tuple[np.ndarray, int]:
        background = images.carved(v)
        uv, z = project_points(xyz, v.R, v.t, v.K, v.dist)
        H, W = background.shape
        with np.errstate(invalid="ignore"):
            u = np.rint(uv[:, 0])
            w = np.rint(uv[:, 1])
            idx = np.flatnonzero((z > 1e-9) & (u >= 0) & (u < W) & (w >= 0) & (w < H))
        return idx[background[w[idx].astype(np.int64), u[idx].astype(np.int64)]], len(idx)

    # numpy lets go of the GIL on these whole-array steps, so views run on threads
    with ThreadPoolExecutor(thread_count(threads)) as pool:
        return list(pool.map(missed, views))


def _count_misses(n_points: int, missed: list[tuple[np.ndarray, int]]) -> np.ndarray:
    """For each point, the number of views in which it lands on background."""
    misses = np.zeros(n_points, np.int32)
    for idx, _ in missed:
        misses[idx] += 1
    return misses


def _outline_misses(xyz: np.ndarray, views: list[_View], images: _Images, threads: int
                    ) -> np.ndarray:
    """For each point, the number of views in which it lands on background."""
    return _count_misses(len(xyz), _missed_by_view(xyz, views, images, threads))


def _carve(xyz: np.ndarray, rgb: np.ndarray, views: list[_View], images: _Images,
           opts: DensifyOptions) -> tuple[np.ndarray, np.ndarray]:
    """Drop points that land outside the object's outline in ``carve_views`` or more views
    (a silhouette check over every registered view, not only the pair's neighbours)."""
    if opts.carve_views == 0 or len(xyz) == 0:
        return xyz, rgb
    keep = _outline_misses(xyz, views, images, opts.threads) < opts.carve_views
    logger.info("CPU stereo: outline check drops %d of %d points", int((~keep).sum()), len(xyz))
    return xyz[keep], rgb[keep]


# Views are cut out when background fills at least this share of the median one: the demo's
# masked views 74-97 %, controlled videos (black backdrop) 52-85 %, raw frames 0.5-2 % (the
# black turntable: no outline to check against).
MIN_BACKGROUND_SHARE = 0.25


@dataclass(frozen=True)
class OutlineCheck:
    """Where a model's sparse points land on background (outside the object's outline, not
    behind an occluder) in its registered views."""

    outside: float
    """share of the points that land on background in at least one view"""
    view_shares: dict[int, float]
    """image id -> share of the points in front of that view and in its frame that land on
    background there"""
    outside_often: float = 0.0
    """share of the points that land on background in at least :func:`often_views` views"""


# A point of a correct model lands on background in a view now and then (pose error at the
# outline, a box cut short, the edge of an occluder): the demo's multi truck, 40 % behind a
# pillar, puts 24-31 % of its sparse points there in at least one view and 18-25 % in two,
# but 1-8 % in five (the other demo models 0-3 % in five). A model with wrong cameras puts
# its points on background in every view it got wrong: GLOMAP's wrong multi truck model 48 %
# in five. Five views is a quarter of 20: fewer than a quarter of the views registered wrong
# are taken out one by one (reconstruct's view drop), more make the model wrong.
OFTEN_VIEWS = 5


def often_views(n_views: int) -> int:
    """In how many views a point must land on background to count in ``outside_often``:
    ``OFTEN_VIEWS``, or a quarter of the views of a smaller model (at least 2)."""
    return max(2, min(OFTEN_VIEWS, n_views // 4))


def outline_check(rec, images: Path, masks: Path | None = None,
                  options: DensifyOptions | None = None, occluders: Path | None = None
                  ) -> OutlineCheck | None:
    """The model's outline check; None when it has no points or the views are not cut out
    (background under ``MIN_BACKGROUND_SHARE`` of the median view).

    Every point of the object projects inside its silhouette in every view, whichever side
    faces the camera, so a correct model keeps ``outside`` near zero; one whose cameras are
    wrong (GLOMAP collapsed into a mirrored or folded solution) puts its points on background
    in the views it got wrong, and a single view registered with a wrong pose puts much of the
    object on background in its own image (the multi demo's truck: 0.56 for two views 33-36
    degrees off, at most 0.09 for the others). Cheap: the sparse points, one image read per
    view.
    """
    opts = options or DensifyOptions()
    xyz = np.array([p.xyz for p in rec.points3D.values()], dtype=np.float64).reshape(-1, 3)
    if len(xyz) == 0:
        return None
    views = _views(rec, opts.max_image_size)
    source = _Images(images, masks, opts, occluders)
    if float(np.median([source.carved(v).mean() for v in views])) < MIN_BACKGROUND_SHARE:
        return None
    missed = _missed_by_view(xyz, views, source, opts.threads)
    misses = _count_misses(len(xyz), missed)
    return OutlineCheck(
        outside=float((misses >= 1).mean()),
        view_shares={v.image_id: len(idx) / max(n, 1)
                     for v, (idx, n) in zip(views, missed, strict=True)},
        outside_often=float((misses >= often_views(len(views))).mean()))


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


def _fuse(xyz: np.ndarray, rgb: np.ndarray, extent: float, opts: DensifyOptions
          ) -> tuple[np.ndarray, np.ndarray]:
    """Voxel-grid average (bounds the output), then the statistical outlier filter."""
    if len(xyz) == 0:
        return xyz, rgb.astype(np.uint8)
    xyz, rgb = _voxel_mean(xyz, rgb, max(opts.voxel_fraction * extent, 1e-9))
    keep = statistical_outliers(xyz, opts.outlier_k, opts.outlier_std, opts.threads)
    return xyz[keep], rgb[keep]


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
    views = _views(rec, opts.max_image_size)
    pairs = select_pairs(views, sparse.centre, opts)                       # phase 1
    logger.info("CPU stereo: %d pairs from %d views", len(pairs), len(views))
    source = _Images(images, masks, opts, occluders)
    with _opencv_threads(opts.threads):
        clouds = _match_pairs(views, pairs, source, sparse, opts)                  # phase 2
        if not clouds:
            return DenseCloud.empty(time.perf_counter() - t0)
        n_raw = sum(len(c.world) for c in clouds)
        n_vertical = sum(c.vertical for c in clouds)
        xyz, rgb = _consistent_points(clouds, sparse.centre, opts)                 # phase 3
        n_consistent = len(xyz)
        xyz, rgb = _carve(xyz, rgb, views, source, opts)
        n_outside = n_consistent - len(xyz)
    xyz, rgb = drop_dark_points(xyz, rgb, opts.dark_point_max)
    xyz, rgb = _fuse(xyz, rgb, sparse.extent, opts)
    seconds = time.perf_counter() - t0
    logger.info("CPU stereo: %d raw -> %d fused points from %d pairs in %.1f s",
                n_raw, len(xyz), len(clouds), seconds)
    return DenseCloud(xyz, rgb, len(clouds), n_raw, seconds, n_vertical, n_consistent, n_outside)
