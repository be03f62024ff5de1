"""``subscene reference``: clean a controlled reconstruction into a reference cloud.

The paper cleaned its references by hand (Table 2: noisy vs clean point counts); this does the
same automatically, step by step, counting points after each step:

0. black: a controlled capture has a black background and a matt-black turntable, and the
   points CPU stereo places on them are noise: a slab several millimetres thick under the
   object (29-64 % of the demo's controlled points), blobs beside its base. Points whose
   brightest channel is at or below ``dark_max`` go (the object's own dark texture spots
   lose a few points; its surface is seen in many other pixels);
1. turntable: RANSAC fit of the dominant plane (the turntable top); points on it or below it
   are removed. "Up" is the side holding the camera centres when they are given, else the
   side holding more of the remaining points above the disc;
2. footprint: points whose projection falls outside the turntable disc (background) go;
3. statistical outliers (Open3D ``remove_statistical_outlier``);
4. clusters: DBSCAN with eps from the point spacing keeps the biggest connected part and the
   parts next to it that are not crumbs (a broccoli's stem, which stereo separates from the
   head by a gap where the head's underside is hidden).

The dimensions are measured on the surface the points sample, each point projected onto the
plane of its neighbours: the extremes of the raw points lie a noise amplitude outside it.
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from subscene.core.atomic import exit_on_sigterm
from subscene.core.errors import InputError
from subscene.core.jsonio import write_json
from subscene.core.options import add_options, from_args, opt, validate
from subscene.core.plyio import read_ply, write_ply
from subscene.core.threads import thread_count
from subscene.evaluation.dimensions import dimensions, project_to_surface
from subscene.evaluation.evaluate import EvaluateOptions, mesh_metrics
from subscene.evaluation.register import limit_open3d_threads
from subscene.reconstruction.scale import read_scale_factor

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReferenceOptions:
    """Cleaning settings (distances in cloud units; none = derived from the point spacing)."""

    dark_max: int = opt(20, min=0, max=255)
    """remove points whose brightest channel is at or below this (a controlled capture's black
    background and turntable; the demo's turntable renders at 9 +- 2); 0: keep every colour"""
    plane: bool = True
    """remove the dominant plane (turntable) and everything below it"""
    plane_dist: float | None = opt(None, gt=0.0)
    """RANSAC inlier distance for the plane fit; none: 2 x spacing"""
    max_planes: int = opt(4, min=1)
    """dominant planes tried, largest first, before concluding there is no turntable"""
    min_plane_fraction: float = opt(0.03, gt=0.0, max=1.0)
    """a turntable candidate holds at least this fraction of the points"""
    min_ring_fraction: float = opt(0.3, min=0.0, max=1.0)
    """a turntable candidate has at least this fraction of its points outside the object's
    shadow: 0.5-0.9 for turntables, 0.20 for the plane through the demo airplane's wings and
    tailplane, which 0.1 accepted (a reference 17.6 of 27 mm tall)"""
    max_axis_angle_deg: float = opt(20.0, min=0.0, max=90.0)
    """with cameras: max angle between the plane normal and the camera orbit's axis"""
    footprint: bool = True
    """remove points outside the turntable disc (needs the plane)"""
    footprint_margin: float = opt(1.05, gt=0.0)
    """disc radius multiplier (disc radius = 99th percentile of plane inliers' radius)"""
    sor_neighbors: int = opt(20, min=0)
    """statistical outlier removal: neighbours (0: skip the step)"""
    sor_std: float = opt(2.0, gt=0.0)
    """statistical outlier removal: standard-deviation ratio"""
    cluster: bool = True
    """keep the largest DBSCAN cluster and the substantial ones beside it"""
    cluster_min_fraction: float = opt(0.02, min=0.0, max=1.0)
    """another cluster stays when it holds at least this fraction of the largest one's points"""
    cluster_max_gap: float = opt(0.2, min=0.0)
    """... and lies within this fraction of the largest cluster's diagonal from it (the demo
    broccoli's stem: 15 % of the head's points, 22 mm below it, diagonal 146 mm)"""
    surface_k: int = opt(30, min=0)
    """neighbours of the local plane each point is projected onto before measuring the
    dimensions (0: measure the raw points)"""
    surface_voxel: float = opt(4.0, min=0.0)
    """fit those planes among the voxel means of the cloud, voxels of this many point
    spacings: stereo errors are correlated across a matching window (about 1.7 mm wide on
    the demo's clouds), far wider than 30 neighbours (0.4 mm), and their tails set the
    extremes a box is measured on; 0: among the points themselves"""
    cluster_eps: float | None = opt(None, gt=0.0)
    """DBSCAN eps; none: 1.5 x median distance to the cluster_min_points-th neighbour"""
    cluster_min_points: int = opt(10, min=1)
    """DBSCAN min_points"""
    max_cluster_points: int = opt(300_000, min=1000)
    """cluster a voxel-downsampled copy above this size (labels carried back by nearest point)"""
    units: str = opt("mm", choices=("mm", "sfm"))
    """units of the cloud (reported)"""
    seed: int = opt(0, min=0)
    """seed of the plane RANSAC and of point subsampling"""
    threads: int = opt(0, min=0)
    """CPU threads for KD-tree queries and Open3D (0: all cores)"""

    def __post_init__(self) -> None:
        validate(self, "reference")


def point_spacing(xyz: np.ndarray, k: int = 1, sample: int = 20000, seed: int = 0,
                  workers: int = -1) -> float:
    """Median distance to the k-th nearest neighbour (on a random subset for large clouds)."""
    if len(xyz) <= k:
        return 0.0
    rng = np.random.default_rng(seed)
    q = xyz if len(xyz) <= sample else xyz[rng.choice(len(xyz), sample, replace=False)]
    d, _ = cKDTree(xyz).query(q, k=k + 1, workers=workers)
    return float(np.median(d[:, k]))


def _pcd(xyz: np.ndarray):
    import open3d as o3d

    p = o3d.geometry.PointCloud()
    p.points = o3d.utility.Vector3dVector(np.ascontiguousarray(xyz, dtype=np.float64))
    return p


PLANE_SAMPLE = 50_000
"""points the plane RANSAC scores its hypotheses on; its inliers are then taken from all"""


def _fit_plane(xyz: np.ndarray, dist: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    import open3d as o3d

    # A plane holding a few percent of the cloud holds as many percent of a random subset,
    # so the subset ranks the hypotheses as the whole cloud would; on 500 K points Open3D's
    # 2000 iterations over the whole cloud took 5 s per candidate plane.
    sample = xyz
    if len(xyz) > PLANE_SAMPLE:
        sample = xyz[np.random.default_rng(seed).choice(len(xyz), PLANE_SAMPLE, replace=False)]
    o3d.utility.random.seed(seed)
    model, _ = _pcd(sample).segment_plane(distance_threshold=dist, ransac_n=3, num_iterations=2000)
    model = np.asarray(model, dtype=np.float64)
    inl = np.flatnonzero(np.abs(xyz @ model[:3] + model[3]) <= dist * np.linalg.norm(model[:3]))
    if len(inl) < 3:
        return model, inl
    # least-squares refit on the inliers: RANSAC's 3-point plane is tilted by noise
    c = xyz[inl].mean(0)
    _, _, vt = np.linalg.svd(xyz[inl] - c, full_matrices=False)
    n = vt[2]
    return np.append(n, -n @ c), inl


def _camera_axis(centres: np.ndarray | None) -> np.ndarray | None:
    """Normal of the camera orbit (the turntable axis for a turntable capture), or None."""
    if centres is None or len(centres) < 3:
        return None
    c = np.asarray(centres, dtype=np.float64)
    _, sv, vt = np.linalg.svd(c - c.mean(0), full_matrices=False)
    if sv[1] < 0.1 * sv[0]:  # cameras on a line: no orbit plane
        return None
    return vt[2]


def _ring_fraction(xyz: np.ndarray, plane: np.ndarray, inl: np.ndarray, above: np.ndarray,
                   gap: float, workers: int = -1) -> float:
    """Fraction of plane inliers with no off-plane point above them (within ``gap``, in 2D)."""
    if not above.any():
        return 1.0
    n = plane[:3]
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    basis = np.stack([e1, e2], 1)
    d, _ = cKDTree(xyz[above] @ basis).query(xyz[inl] @ basis, k=1, workers=workers)
    return float((d > gap).mean())


def _find_turntable(
    xyz: np.ndarray, spacing: float, opt: ReferenceOptions, centres: np.ndarray | None, rep: dict,
    candidates: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float] | None:
    """The turntable plane (oriented up), heights, radii, cut and disc radius; None if absent.

    A large flat face of the object is also a dominant plane, so candidates are accepted only
    when the object lies on one side of them (>= 90% of the off-plane points above the disc),
    when part of the plane lies outside the object's shadow (the ring of the disc around the
    object), and, with cameras, when the plane is normal to the camera orbit's axis with the
    object on the cameras' side.
    """
    dist = opt.plane_dist or 2 * spacing
    axis = _camera_axis(centres)
    live = np.ones(len(xyz), dtype=bool) if candidates is None else candidates
    pool = np.flatnonzero(live)
    n_live = len(pool)
    rep["plane_candidates"] = []
    for _ in range(opt.max_planes):
        if len(pool) < max(10, opt.min_plane_fraction * n_live):
            break
        plane, inl_local = _fit_plane(xyz[pool], dist, opt.seed)
        inl = pool[inl_local]
        if len(inl) < opt.min_plane_fraction * n_live:
            break
        pool = np.setdiff1d(pool, inl, assume_unique=True)
        h = xyz @ plane[:3] + plane[3]
        # removal threshold from the inliers' own spread, so that a clean turntable does not eat
        # the object's lowest millimetres
        mad = float(np.median(np.abs(h[inl] - np.median(h[inl]))))
        cut = max(3 * 1.4826 * mad, 0.5 * spacing)
        centre = xyz[inl].mean(0)
        r = np.linalg.norm(xyz - centre - np.outer(h - (centre @ plane[:3] + plane[3]), plane[:3]), axis=1)
        disc_r = float(np.percentile(r[inl], 99)) * opt.footprint_margin
        inside = (r <= disc_r) & live
        above, below = int((inside & (h > cut)).sum()), int((inside & (h < -cut)).sum())
        cand = {"n_inliers": int(len(inl)), "normal": plane[:3].tolist(), "above": above,
                "below": below}
        rep["plane_candidates"].append(cand)
        side = 1.0 if above >= below else -1.0
        one_sided = max(above, below) >= 0.9 * max(above + below, 1)
        ring = _ring_fraction(xyz, plane, inl, inside & (h * side > cut), 4 * spacing,
                              opt.threads)
        cand["ring_fraction"] = ring
        # a turntable reaches beyond the object's footprint; an object's flat bottom does not
        one_sided &= ring >= opt.min_ring_fraction
        if axis is not None:
            aligned = abs(float(plane[:3] @ axis)) >= np.cos(np.radians(opt.max_axis_angle_deg))
            cam_side = np.sign(np.median(np.asarray(centres) @ plane[:3] + plane[3]))
            cand["aligned_with_cameras"] = bool(aligned)
            if not (aligned and one_sided and cam_side == side):
                cand["accepted"] = False
                continue
            rep["up_from"] = "cameras"
        else:
            if not one_sided:
                cand["accepted"] = False
                continue
            rep["up_from"] = "points above the disc"
        cand["accepted"] = True
        plane = plane * side
        rep["n_plane_inliers"] = int(len(inl))
        return plane, h * side, r, cut, disc_r
    rep["plane_note"] = "no turntable plane found; plane and footprint steps skipped"
    return None


def clean_arrays(
    xyz: np.ndarray, options: ReferenceOptions | None = None, camera_centres: np.ndarray | None = None,
    rgb: np.ndarray | None = None,
) -> tuple[np.ndarray, dict]:
    """Boolean mask of the points to keep and the cleaning report (``rgb``: the points'
    colours, for the black step; without them that step is skipped)."""
    # every step below hands this to scipy/Open3D as a worker count, so resolve 0 once
    opt = options or ReferenceOptions()
    opt = replace(opt, threads=thread_count(opt.threads))
    n = len(xyz)
    keep = np.ones(n, dtype=bool)
    rep: dict = {"status": "ok", "reason": "", "units": opt.units, "n_input": int(n)}
    if n < 10:
        rep.update(status="NA", reason=f"cloud has {n} points", n_output=int(n))
        return keep, rep
    spacing = point_spacing(xyz, seed=opt.seed, workers=opt.threads)
    rep["spacing"] = spacing
    if opt.dark_max > 0 and rgb is not None and len(rgb) == n:
        keep &= np.asarray(rgb).max(axis=1) > opt.dark_max
        rep["n_after_dark"] = int(keep.sum())
        if not keep.any():
            rep.update(status="NA", reason=f"every point is black (brightest channel <= "
                       f"{opt.dark_max}); lower --dark-max", n_output=0)
            return keep, rep
    up = None
    if opt.plane:
        found = _find_turntable(xyz, spacing, opt, camera_centres, rep, keep)
        if found is None:
            rep["n_after_plane"] = int(keep.sum())
            axis = _camera_axis(camera_centres)
            if axis is not None:  # still the best "up" for the dimensions
                side = np.sign((np.asarray(camera_centres).mean(0) - xyz.mean(0)) @ axis) or 1.0
                up = axis * side
                rep.update(up=up.tolist(), up_from="camera orbit axis")
        else:
            plane, h, r, cut, disc_r = found
            up = plane[:3]
            keep &= h > cut
            rep.update(plane=plane.tolist(), up=up.tolist(), plane_cut=cut, disc_radius=disc_r,
                       n_after_plane=int(keep.sum()))
            if opt.footprint:
                keep &= r <= disc_r
                rep["n_after_footprint"] = int(keep.sum())
    if opt.sor_neighbors > 0 and keep.sum() > opt.sor_neighbors:
        idx = np.flatnonzero(keep)
        _, kept = _pcd(xyz[idx]).remove_statistical_outlier(opt.sor_neighbors, opt.sor_std)
        m = np.zeros(len(idx), dtype=bool)
        m[np.asarray(kept, dtype=np.int64)] = True
        keep[idx[~m]] = False
        rep["n_after_outliers"] = int(keep.sum())
    if opt.cluster and keep.sum() > opt.cluster_min_points:
        idx = np.flatnonzero(keep)
        # eps from the DBSCAN core distance (k = min_points), so most surface points are core
        # points whatever the sampling: nearest-neighbour spacing fragments random samples
        eps = opt.cluster_eps or 1.5 * point_spacing(xyz[idx], k=opt.cluster_min_points,
                                                     seed=opt.seed, workers=opt.threads)
        labels = _body_clusters(xyz[idx], eps, opt)
        keep[idx[~labels]] = False
        rep.update(cluster_eps=eps, n_after_cluster=int(keep.sum()))
    rep["n_output"] = int(keep.sum())
    if rep["n_output"] == 0:
        rep.update(status="NA", reason="cleaning removed every point")
    else:
        pts = xyz[keep]
        if opt.surface_k > 0 and len(pts) > opt.surface_k:
            pts = project_to_surface(pts, opt.surface_k, workers=opt.threads,
                                     voxel=opt.surface_voxel * spacing)
        rep["dimensions"] = dimensions(pts, up)
        rep["dimensions"].update(surface_k=opt.surface_k, surface_voxel=opt.surface_voxel)
    return keep, rep


def _body_clusters(xyz: np.ndarray, eps: float, opt: ReferenceOptions) -> np.ndarray:
    pts = xyz
    back = None
    if len(xyz) > opt.max_cluster_points:
        # DBSCAN on a voxel grid finer than eps, labels carried back to every point
        voxel = eps / 2
        keys = np.floor(xyz / voxel).astype(np.int64)
        _, first, back = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        pts = xyz[first]
        back = back.ravel()
    labels = np.asarray(_pcd(pts).cluster_dbscan(eps=eps, min_points=opt.cluster_min_points))
    if back is not None:
        labels = labels[back]
    valid = labels >= 0
    if not valid.any():
        return np.ones(len(xyz), dtype=bool)
    sizes = np.bincount(labels[valid])
    biggest = int(sizes.argmax())
    keep = labels == biggest
    others = [c for c in np.flatnonzero(sizes >= opt.cluster_min_fraction * sizes[biggest])
              if c != biggest]
    if not others:
        return keep
    main = xyz[keep]
    reach = opt.cluster_max_gap * float(np.linalg.norm(main.max(0) - main.min(0)))
    tree = cKDTree(main)
    for label in others:
        part = labels == label
        gap, _ = tree.query(xyz[part], k=1, distance_upper_bound=reach, workers=opt.threads)
        if np.isfinite(gap).any():
            keep |= part
    return keep


def _camera_centres(path: Path, factor: float) -> np.ndarray:
    import pandas as pd

    if not path.is_file():
        raise InputError(f"cameras table not found: {path}")
    df = pd.read_csv(path)
    cols = ["cx_world", "cy_world", "cz_world"]
    if not set(cols) <= set(df.columns):
        raise InputError(f"{path}: needs columns {cols} (reconstruct's cameras.csv)")
    return df[cols].to_numpy(dtype=np.float64) * factor


def clean_reference(
    cloud: Path, out: Path, report: Path, options: ReferenceOptions | None = None,
    cameras: Path | None = None, camera_scale: float = 1.0, scale_report: Path | None = None,
    mesh: Path | None = None,
) -> tuple[Path | None, Path]:
    """Clean ``cloud`` into ``out`` (PLY) and write the step counts to ``report`` (JSON).

    With ``mesh`` (a generated scene's true mesh), the cleaned reference is registered to it
    and measured like any cloud (the ``*_gt`` keys of eval.json): how far the reference itself
    is from the truth, and the transform that lets each evaluated cloud reach the mesh
    through its reference.

    Camera centres are in SfM units; a cloud scaled to mm needs them scaled too: by
    ``camera_scale``, or by the factor of ``scale_report`` (scale.json; an NA scale leaves the
    cameras out, since the cloud is then empty anyway).
    """
    opt = options or ReferenceOptions()
    if scale_report is not None:
        factor = read_scale_factor(Path(scale_report))
        if factor is None:
            logger.warning("reference: %s is NA; camera centres are not used", scale_report)
            cameras = None
        else:
            camera_scale = factor
    xyz, rgb = read_ply(cloud)
    centres = _camera_centres(Path(cameras), camera_scale) if cameras else None
    logger.info("reference: cleaning %s (%d points)", cloud, len(xyz))
    keep, rep = clean_arrays(xyz, opt, centres, rgb)
    rep = {"cloud": str(cloud), **rep, "camera_scale": camera_scale if cameras else None,
           "options": asdict(opt)}
    written = None
    if mesh is not None:
        rep["mesh"] = str(mesh)
        if rep["status"] == "ok":
            logger.info("reference: measuring the cleaned cloud against %s", mesh)
            rep.update(mesh_metrics(xyz[keep], Path(mesh), EvaluateOptions(threads=opt.threads)))
        else:
            rep.update(status_gt="NA", reason_gt=rep["reason"])
    if rep["status"] == "ok":
        write_ply(out, xyz[keep], None if rgb is None else rgb[keep])
        written = Path(out)
    else:
        # An empty reference keeps the workflow's files in place; its report says NA and why.
        write_ply(out, np.zeros((0, 3)))
    write_json(report, rep)
    logger.info("reference: %d -> %d points", rep["n_input"], rep["n_output"])
    return written, Path(report)


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("cloud", type=Path, help="controlled reconstruction (PLY)")
    p.add_argument("--out", type=Path, required=True, help="cleaned reference cloud (PLY)")
    p.add_argument("--report", type=Path, required=True, help="cleaning report (JSON)")
    p.add_argument("--cameras", type=Path,
                   help="cameras.csv: camera centres decide which side is up")
    p.add_argument("--mesh", type=Path,
                   help="true mesh of the subject (generated scenes): also measure the "
                        "reference against it (mean_gt, sd_gt ... in the report)")
    scaling = p.add_mutually_exclusive_group()
    scaling.add_argument("--scale-report", type=Path,
                         help="scale.json of the cloud: its scale_factor brings the camera "
                              "centres (SfM units) to the cloud's mm")
    scaling.add_argument("--camera-scale", type=float, default=1.0,
                         help="multiply camera centres by this (default: 1)")
    add_options(p, ReferenceOptions)


def run_cli(args: argparse.Namespace) -> int:
    opt = from_args(ReferenceOptions, args)
    limit_open3d_threads(opt.threads)
    with exit_on_sigterm():
        clean_reference(args.cloud, args.out, args.report, opt, args.cameras, args.camera_scale,
                        scale_report=args.scale_report, mesh=args.mesh)
    return 0
