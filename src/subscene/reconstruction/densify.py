"""CPU densification of a sparse COLMAP model by rectified two-view stereo (no CUDA needed).

COLMAP's patch-match MVS needs CUDA. On CPU we instead pair each registered view with a
neighbour at a useful baseline, rectify the pair with OpenCV from COLMAP's poses and
intrinsics (undistorting at the same time), run semi-global matching with a left-right check
inside the object's pixels, triangulate, and keep only points that the depth maps of other
pairs confirm (multi-view depth agreement). A voxel grid bounds the output and a statistical
outlier filter removes stragglers. The disparity search range of each pair comes from the
sparse points both views see, which keeps SGBM fast and free of gross mismatches.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree

from subscene.core.colmap_io import opencv_camera
from subscene.core.errors import InputError

logger = logging.getLogger(__name__)


@dataclass
class DensifyOptions:
    """CPU stereo densification settings."""

    max_image_size: int = 640
    """longest image side for stereo matching (larger images are downscaled; speed)"""
    min_angle_deg: float = 4.0
    """smallest angle between the two views of a pair, seen from the scene centre"""
    max_angle_deg: float = 25.0
    target_angle_deg: float = 10.0
    """preferred pair angle: wider is more precise, narrower matches more pixels"""
    block_size: int = 5
    """SGBM window size (odd)"""
    max_lr_diff: float = 1.0
    """left-right consistency: largest disagreement in pixels"""
    black_threshold: int = 10
    """pixels whose channels are all at or below this are masked background (ignored)"""
    mask_erode_px: int = 2
    """shrink the valid region so windows at the object's outline do not straddle the black"""
    min_consistent: int = 2
    """depth maps (the pair's own included) that must agree on a point to keep it"""
    depth_tolerance: float = 0.01
    """relative depth agreement for the multi-view check"""
    check_pairs: int = 8
    """other pairs (nearest by viewing direction) a point is checked against"""
    voxel_fraction: float = 0.0015
    """voxel size as a fraction of the scene's extent (sparse points, 2-98 percentiles)"""
    outlier_k: int = 16
    outlier_std: float = 2.0
    max_pairs: int = 200


@dataclass
class DenseCloud:
    xyz: np.ndarray
    rgb: np.ndarray
    n_pairs: int
    n_raw: int
    seconds: float
    n_vertical: int = 0  # pairs rectified one above the other (matched on transposed images)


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


def _views(rec, max_size: int) -> list[_View]:
    views = []
    for image_id in rec.reg_image_ids():
        im = rec.images[image_id]
        cam = opencv_camera(rec.cameras[im.camera_id])
        pose = im.cam_from_world()
        R = np.asarray(pose.rotation.matrix(), dtype=np.float64)
        t = np.asarray(pose.translation, dtype=np.float64)
        scale = min(1.0, max_size / max(cam.width, cam.height))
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


@dataclass
class _Rectified:
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    vertical: bool
    baseline: float  # in rectified pixels * SfM units: f * B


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


def _sgbm(left: np.ndarray, right: np.ndarray, dmin: int, num: int, block: int) -> np.ndarray:
    cn = 1
    sgbm = cv2.StereoSGBM_create(
        minDisparity=dmin, numDisparities=num, blockSize=block,
        P1=8 * cn * block * block, P2=32 * cn * block * block, disp12MaxDiff=-1,
        uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    return sgbm.compute(left, right).astype(np.float32) / 16.0


def _pair_points(a: _View, b: _View, img_a: np.ndarray, img_b: np.ndarray, val_a: np.ndarray,
                 val_b: np.ndarray, rect: _Rectified, drange: tuple[int, int],
                 opts: DensifyOptions) -> tuple[np.ndarray, np.ndarray, _DepthMap] | None:
    """Triangulated world points + colours of one pair, and its depth map."""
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
    dmin, num = drange
    disp = _sgbm(ga, gb, dmin, num, opts.block_size)
    disp_r = _sgbm(gb[:, ::-1].copy(), ga[:, ::-1].copy(), dmin, num, opts.block_size)[:, ::-1]
    H, W = disp.shape
    ys, xs = np.nonzero(va & (disp >= max(dmin, 0.5)))
    d = disp[ys, xs]
    xr = np.rint(xs - d).astype(int)
    inside = (xr >= 0) & (xr < W)
    ys, xs, d, xr = ys[inside], xs[inside], d[inside], xr[inside]
    dr = disp_r[ys, xr]
    ok = vb[ys, xr] & (dr >= dmin) & (np.abs(dr - d) <= opts.max_lr_diff)
    ys, xs, d = ys[ok], xs[ok], d[ok]
    if len(d) == 0:
        return None
    # rectified pixel (u along the baseline, v across it) -> rectified camera coordinates
    P = rect.P1
    Z = rect.baseline / d
    if rect.vertical:
        u_px, v_px = ys, xs  # transposed back: image x = row of the transposed array
        X = (u_px - P[0, 2]) / P[0, 0] * Z
        Y = (v_px - P[1, 2]) / P[1, 1] * Z
    else:
        X = (xs - P[0, 2]) / P[0, 0] * Z
        Y = (ys - P[1, 2]) / P[1, 1] * Z
    Xr = np.stack([X, Y, Z], axis=1)
    R_rw = rect.R1 @ a.R  # rectified-cam1 from world
    t_rw = rect.R1 @ a.t
    world = (R_rw.T @ (Xr.T - t_rw[:, None])).T
    rgb = ra[ys, xs][:, ::-1]
    depth = np.zeros((H, W), np.float32)
    depth[ys, xs] = Z
    if rect.vertical:
        depth = depth.T.copy()
    dm = _DepthMap(R_rw, t_rw, P[:, :3].copy(), depth, a.centre)
    return world, rgb, dm


def _support(world: np.ndarray, dm: _DepthMap, tol: float) -> np.ndarray:
    """1 where the depth map sees the point at the same depth, else 0."""
    Xc = dm.R @ world.T + dm.t[:, None]
    z = Xc[2]
    out = np.zeros(len(world), np.int32)
    front = z > 1e-9
    uv = dm.K @ Xc[:, front]
    u = np.rint(uv[0] / uv[2]).astype(int)
    v = np.rint(uv[1] / uv[2]).astype(int)
    H, W = dm.depth.shape
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    idx = np.flatnonzero(front)[inside]
    zm = dm.depth[v[inside], u[inside]]
    agree = (zm > 0) & (np.abs(zm - z[idx]) <= tol * zm)
    out[idx[agree]] = 1
    return out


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


def statistical_outliers(xyz: np.ndarray, k: int, std_ratio: float) -> np.ndarray:
    """Keep-mask: mean distance to the k nearest neighbours within mean + std_ratio * SD."""
    if len(xyz) <= k:
        return np.ones(len(xyz), bool)
    dist, _ = cKDTree(xyz).query(xyz, k=k + 1)
    mean_d = dist[:, 1:].mean(axis=1)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def densify(rec, images: Path, masks: Path | None = None,
            options: DensifyOptions | None = None) -> DenseCloud:
    """Dense coloured points (world = the model's frame) from rectified stereo pairs."""
    opts = options or DensifyOptions()
    t0 = time.perf_counter()
    empty = DenseCloud(np.zeros((0, 3)), np.zeros((0, 3), np.uint8), 0, 0, 0.0)
    xyz_sparse = {int(pid): np.asarray(p.xyz, dtype=np.float64) for pid, p in rec.points3D.items()}
    if len(xyz_sparse) < 10:
        return empty
    centre, extent = _scene_centre_and_extent(np.array(list(xyz_sparse.values())))
    views = _views(rec, opts.max_image_size)
    pairs = select_pairs(views, centre, opts)
    logger.info("CPU stereo: %d pairs from %d views", len(pairs), len(views))
    cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def image(i: int) -> tuple[np.ndarray, np.ndarray]:
        if i not in cache:
            v = views[i]
            img = _load(images / v.name, v)
            mask = masks / f"{v.name}.png" if masks is not None else None
            cache[i] = (img, _valid_mask(img, mask, v, opts))
        return cache[i]

    clouds: list[tuple[np.ndarray, np.ndarray]] = []
    depth_maps: list[_DepthMap] = []
    n_vertical = 0
    for i, j in pairs:
        rect = _rectify(views[i], views[j])
        a, b = i, j
        if rect is None:
            a, b = j, i
            rect = _rectify(views[a], views[b])
        if rect is None:
            continue
        drange = _disparity_range(views[a], views[b], rect, xyz_sparse)
        if drange is None:
            continue
        width = views[a].size[1] if rect.vertical else views[a].size[0]
        if drange[0] + drange[1] >= width:
            # Disparities beyond the image: poses of this pair are degenerate (tiny baseline
            # or points behind a camera); SGBM would try to allocate an absurd cost volume.
            logger.debug("CPU stereo: skipping pair %s-%s (disparity range %s)",
                         views[a].name, views[b].name, drange)
            continue
        (img_a, val_a), (img_b, val_b) = image(a), image(b)
        try:
            res = _pair_points(views[a], views[b], img_a, img_b, val_a, val_b, rect, drange, opts)
        except cv2.error as exc:
            logger.warning("CPU stereo: pair %s-%s failed (%s); skipped",
                           views[a].name, views[b].name, str(exc).strip().splitlines()[-1])
            continue
        if res is None:
            continue
        world, rgb, dm = res
        n_vertical += int(rect.vertical)
        clouds.append((world, rgb))
        depth_maps.append(dm)
    cache.clear()
    if not clouds:
        return empty
    n_raw = sum(len(c[0]) for c in clouds)
    kept_xyz, kept_rgb = [], []
    for p, (world, rgb) in enumerate(clouds):
        # compare against the pairs that look from the most similar directions
        dirs = [_angle(dm.centre - centre, depth_maps[p].centre - centre) for dm in depth_maps]
        order = [q for q in np.argsort(dirs) if q != p][: opts.check_pairs]
        count = np.ones(len(world), np.int32)
        for q in order:
            count += _support(world, depth_maps[q], opts.depth_tolerance)
        keep = count >= opts.min_consistent
        kept_xyz.append(world[keep])
        kept_rgb.append(rgb[keep])
    xyz = np.concatenate(kept_xyz)
    rgb = np.concatenate(kept_rgb)
    if len(xyz) == 0:
        return DenseCloud(xyz, rgb.astype(np.uint8), len(clouds), n_raw,
                          time.perf_counter() - t0, n_vertical)
    xyz, rgb = _voxel_mean(xyz, rgb, max(opts.voxel_fraction * extent, 1e-9))
    keep = statistical_outliers(xyz, opts.outlier_k, opts.outlier_std)
    xyz, rgb = xyz[keep], rgb[keep]
    seconds = time.perf_counter() - t0
    logger.info("CPU stereo: %d raw -> %d fused points from %d pairs in %.1f s",
                n_raw, len(xyz), len(clouds), seconds)
    return DenseCloud(xyz, rgb, len(clouds), n_raw, seconds, n_vertical)
