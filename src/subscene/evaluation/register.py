"""Rigid registration of a cloud onto a reference: robust coarse hypotheses, then ICP.

Coarse hypotheses: the 24 proper rotations that map the source's principal axes onto the
reference's (any order, any sign: partial clouds change which axis has most variance),
FPFH + RANSAC feature matching, and the identity. Each is polished by a short
point-to-plane ICP on voxel-downsampled clouds and scored by its two-way inlier fraction;
the best one is refined coarse-to-fine. The clouds are expected in the same units (mm after
scaling); ``with_scale`` lets the last ICP stage estimate a uniform scale as well.
"""

from __future__ import annotations

import itertools
import logging
import os
import sys
from dataclasses import asdict, dataclass, field

import numpy as np

from subscene.core.options import opt, validate
from subscene.core.threads import thread_count

logger = logging.getLogger(__name__)


METHODS = ("auto", "pca", "fpfh", "icp")


@dataclass(frozen=True)
class RegisterOptions:
    """Registration settings."""

    voxel: float | None = opt(None, gt=0.0)
    """downsampling voxel (cloud units); none: reference bounding-box diagonal / 50"""
    method: str = opt("auto", choices=METHODS)
    """coarse hypotheses: auto (PCA + FPFH/RANSAC + identity), pca, fpfh, icp (identity only)"""
    min_fitness: float = opt(0.2, min=0.0, max=1.0)
    """NA when neither fitness nor coverage reaches this (fraction of points within a voxel)"""
    min_points: int = opt(20, min=3)
    """NA when either cloud has fewer points than this"""
    with_scale: bool = False
    """also estimate a uniform scale in the last ICP stage"""
    full_resolution_points: int = opt(50_000, min=0)
    """last ICP pass on the original points (a random subset of at most this many of each
    cloud); 0: skip. 50 K fix a rigid transform as well as 200 K did (demo means moved by
    under 0.3 %) in a third of the time"""
    seed: int = opt(0, min=0)
    """RANSAC seed (results are deterministic for a given seed)"""
    threads: int = opt(0, min=0, cli=False)
    """threads of the KD-tree queries (the stage's --threads); 0: all cores"""

    def __post_init__(self) -> None:
        validate(self, "registration")


def limit_open3d_threads(threads: int) -> None:
    """Open3D's OpenMP reads OMP_NUM_THREADS when it is loaded: set it before the first import.

    -1 leaves the default (every core). Once Open3D is loaded its pool is fixed, so this only
    works from a command's start, which is where the stages call it.
    """
    if threads > 0 and "open3d" not in sys.modules:
        os.environ["OMP_NUM_THREADS"] = str(threads)


@dataclass
class Registration:
    """Result: ``transform`` maps source coordinates onto the reference."""

    status: str
    reason: str = ""
    transform: np.ndarray = field(default_factory=lambda: np.eye(4))
    fitness: float = 0.0
    """fraction of source points within ``threshold`` of the reference after alignment"""
    coverage: float = 0.0
    """fraction of reference points within ``threshold`` of the aligned source"""
    rmse: float = float("nan")
    """RMS distance of the source inliers"""
    threshold: float = float("nan")
    scale: float = 1.0
    hypothesis: str = ""

    def to_dict(self) -> dict:
        d = asdict(self)
        d["transform"] = np.asarray(self.transform).tolist()
        return d


def _o3d():
    import open3d as o3d  # heavy import, only when registering

    return o3d


def _pcd(xyz: np.ndarray):
    o3d = _o3d()
    p = o3d.geometry.PointCloud()
    p.points = o3d.utility.Vector3dVector(np.ascontiguousarray(xyz, dtype=np.float64))
    return p


def _prepare(xyz: np.ndarray, voxel: float):
    o3d = _o3d()
    p = _pcd(xyz).voxel_down_sample(voxel)
    p.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * voxel, max_nn=30))
    return p


def _pca_frame(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = xyz.mean(0)
    _, _, vt = np.linalg.svd(xyz - c, full_matrices=False)
    return c, vt  # rows: principal axes, decreasing variance


def _pca_hypotheses(src: np.ndarray, tgt: np.ndarray) -> list[tuple[str, np.ndarray]]:
    cs, vs = _pca_frame(src)
    ct, vt = _pca_frame(tgt)
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[list(range(3)), list(perm)] = signs  # source axis i -> target axis perm[i]
            rot = vt.T @ m.T @ vs
            if np.linalg.det(rot) < 0:
                continue
            t = np.eye(4)
            t[:3, :3] = rot
            t[:3, 3] = ct - rot @ cs
            out.append((f"pca{perm}{tuple(int(s) for s in signs)}", t))
    return out


def _fpfh_hypothesis(src_d, tgt_d, voxel: float, seed: int) -> np.ndarray | None:
    o3d = _o3d()
    reg = o3d.pipelines.registration
    param = o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100)
    fs = reg.compute_fpfh_feature(src_d, param)
    ft = reg.compute_fpfh_feature(tgt_d, param)
    o3d.utility.random.seed(seed)
    dist = 1.5 * voxel
    result = reg.registration_ransac_based_on_feature_matching(
        src_d, tgt_d, fs, ft, True, dist,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
         reg.CorrespondenceCheckerBasedOnDistance(dist)],
        reg.RANSACConvergenceCriteria(100000, 0.999),
    )
    if len(result.correspondence_set) < 3:
        return None
    return np.asarray(result.transformation)


def _icp(src, tgt, init: np.ndarray, dist: float, iters: int, scale: bool = False):
    o3d = _o3d()
    reg = o3d.pipelines.registration
    if scale:
        est = reg.TransformationEstimationPointToPoint(with_scaling=True)
    else:
        est = reg.TransformationEstimationPointToPlane()
    # 1e-6: converged to far below a micrometre; at 1e-9 every pass ran all its iterations
    crit = reg.ICPConvergenceCriteria(relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=iters)
    return reg.registration_icp(src, tgt, dist, init, est, crit)


def _two_way(src, tgt, t: np.ndarray, dist: float, workers: int = -1
             ) -> tuple[float, float, float]:
    """Fitness both ways and the inlier RMSE, as Open3D's ``evaluate_registration`` defines
    them, computed with a KD-tree and a sequential sum: Open3D's own reduction runs in
    parallel and its RMSE changes in the last digits from run to run, which then decided
    ties between hypotheses differently on a rerun."""
    from scipy.spatial import cKDTree

    a = apply_transform(np.asarray(src.points), t)
    b = np.asarray(tgt.points)
    # threads do not change a nearest distance, so the figures stay exact
    d_ab, _ = cKDTree(b).query(a, k=1, distance_upper_bound=dist, workers=workers)
    d_ba, _ = cKDTree(a).query(b, k=1, distance_upper_bound=dist, workers=workers)
    inl = np.isfinite(d_ab) & (d_ab <= dist)
    fit = float(inl.mean()) if len(a) else 0.0
    cov = float((np.isfinite(d_ba) & (d_ba <= dist)).mean()) if len(b) else 0.0
    rmse = float(np.sqrt(np.mean(d_ab[inl] ** 2))) if inl.any() else 0.0
    return fit, cov, rmse


def _near_box(xyz: np.ndarray, target: np.ndarray, margin: float) -> np.ndarray:
    """Mask of the points of ``xyz`` inside ``target``'s bounding box grown by ``margin``."""
    lo, hi = target.min(0) - margin, target.max(0) + margin
    return np.all((xyz >= lo) & (xyz <= hi), axis=1)


def _full_resolution_icp(source: np.ndarray, target: np.ndarray, t: np.ndarray, fine: float,
                         dist: float, opt: RegisterOptions) -> np.ndarray:
    o3d = _o3d()
    rng = np.random.default_rng(opt.seed)
    cap = opt.full_resolution_points
    src = source if len(source) <= cap else source[rng.choice(len(source), cap, replace=False)]
    # The target is subsampled too: point-to-plane ICP needs its normals, not all its points,
    # and against a whole 600 K-point reference this pass took 18 s of an evaluate job's 30.
    tgt = target if len(target) <= cap else target[rng.choice(len(target), cap, replace=False)]
    tgt_p = _pcd(tgt)
    tgt_p.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * fine, max_nn=30))
    return np.asarray(_icp(_pcd(src), tgt_p, t, dist, 30).transformation)


def _best_coarse(src_d, tgt_d, voxel: float, opt: RegisterOptions, init: np.ndarray | None
                 ) -> tuple[str, np.ndarray]:
    """The coarse hypothesis (name, transform) whose short ICP pairs most of both clouds:
    ``init`` alone when given, else identity, PCA axes and FPFH+RANSAC as ``opt.method`` says."""
    if init is not None:
        hyps: list[tuple[str, np.ndarray]] = [("given", np.asarray(init, dtype=np.float64))]
    else:
        hyps = [("identity", np.eye(4))]
        if opt.method in ("auto", "pca"):
            hyps += _pca_hypotheses(np.asarray(src_d.points), np.asarray(tgt_d.points))
        if opt.method in ("auto", "fpfh"):
            t = _fpfh_hypothesis(src_d, tgt_d, voxel, opt.seed)
            if t is not None:
                hyps.append(("fpfh", t))
    best = None
    for name, t0 in hyps:
        res = _icp(src_d, tgt_d, t0, 3 * voxel, 20)
        t = snap_transform(np.asarray(res.transformation))
        fit, cov, rmse = _two_way(src_d, tgt_d, t, 1.5 * voxel, thread_count(opt.threads))
        score = (fit + cov) / 2
        if best is None or score > best[0] + 1e-9 or (abs(score - best[0]) <= 1e-9 and rmse < best[3]):
            best = (score, name, t, rmse)
    assert best is not None
    logger.info("registration: best coarse hypothesis %s (score %.3f of %d)", best[1], best[0],
                len(hyps))
    return best[1], best[2]


def register(source: np.ndarray, target: np.ndarray, options: RegisterOptions | None = None,
             init: np.ndarray | None = None) -> Registration:
    """Find the rigid transform (optionally with scale) that maps ``source`` onto ``target``.

    ``init``: a transform already known to be close (e.g. composed from two registrations);
    it replaces the search over coarse hypotheses, and only the ICP refinement runs.
    """
    opt = options or RegisterOptions()
    source = np.asarray(source, dtype=np.float64).reshape(-1, 3)
    target = np.asarray(target, dtype=np.float64).reshape(-1, 3)
    for name, arr in (("cloud", source), ("reference", target)):
        if len(arr) < opt.min_points:
            return Registration("NA", f"{name} has {len(arr)} points (< {opt.min_points})")
        if not np.isfinite(arr).all():
            return Registration("NA", f"{name} has non-finite coordinates")
    diag = float(np.linalg.norm(target.max(0) - target.min(0)))
    if diag <= 0:
        return Registration("NA", "reference has zero extent")
    voxel = opt.voxel or diag / 50
    src_d, tgt_d = _prepare(source, voxel), _prepare(target, voxel)
    if len(src_d.points) < 6 or len(tgt_d.points) < 6:
        return Registration("NA", f"too few points after {voxel:.4g} voxel downsampling")

    name, t = _best_coarse(src_d, tgt_d, voxel, opt, init)

    # Coarse-to-fine refinement on denser clouds. Normals need a few point spacings of
    # support, so the refinement voxel stays at a quarter of the coarse one; a final
    # threshold below the noise level would cut the inlier set one-sidedly, so stop at v/2.
    fine = voxel / 4
    # A cloud much larger than its reference (a raw cloud with the whole room in it) spent
    # minutes here on points that no ICP pass below can pair with the reference. Only points
    # within the widest pairing distance of the reference's box, plus a quarter of its
    # diagonal for how far the refinement may still move the cloud, take part; a cloud that
    # lies on its reference keeps every point, so its result is unchanged.
    near = _near_box(apply_transform(source, t), target, 2 * voxel + diag / 4)
    source_near = source[near]
    if len(source_near) < len(source):
        logger.info("registration: refining on the %d of %d cloud points near the reference",
                    len(source_near), len(source))
    scale = 1.0
    if len(source_near) >= opt.min_points:
        src_f, tgt_f = _prepare(source_near, fine), _prepare(target, fine)
        for dist in (2 * voxel, voxel, voxel / 2):
            t = np.asarray(_icp(src_f, tgt_f, t, dist, 60).transformation)
        if opt.full_resolution_points:
            # Voxel centroids of two different samplings of one surface do not coincide,
            # which biases ICP by a fraction of the voxel; finish on the original points.
            t = _full_resolution_icp(source_near, target, t, fine, voxel / 2, opt)
        if opt.with_scale:
            t = np.asarray(_icp(src_f, tgt_f, t, voxel / 2, 100, scale=True).transformation)
            scale = float(np.cbrt(np.linalg.det(t[:3, :3])))

    t = snap_transform(t)
    threshold = voxel
    fit, cov, rmse = _two_way(_pcd(source), _pcd(target), t, threshold,
                              thread_count(opt.threads))
    status, reason = "ok", ""
    if max(fit, cov) < opt.min_fitness:
        status = "NA"
        reason = (f"registration failed: only {fit:.1%} of the cloud and {cov:.1%} of the reference "
                  f"lie within {threshold:.4g} of each other (< {opt.min_fitness:.0%})")
    return Registration(status, reason, t, fit, cov, rmse, threshold, scale, name)


SNAP_DECIMALS = 9
"""Decimals a registration transform keeps (rotation terms, translation in cloud units)."""


def snap_transform(t: np.ndarray) -> np.ndarray:
    """Round a transform far below anything measurable (1e-9 of a rotation term moves a point
    100 mm away by 1e-7 mm). Open3D's ICP sums its residuals in parallel in an order that
    changes from run to run, so its transform differs in the 15th digit and every figure
    measured through it would too; rounded, a rerun on the same clouds gives identical files."""
    return np.round(np.asarray(t, dtype=np.float64), SNAP_DECIMALS) + 0.0


def apply_transform(xyz: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to (N, 3) points."""
    t = np.asarray(t, dtype=np.float64)
    return np.asarray(xyz, dtype=np.float64) @ t[:3, :3].T + t[:3, 3]
