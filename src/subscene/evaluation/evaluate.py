"""``subscene evaluate``: register a cloud to a reference and measure C2C distances (paper §4.2).

Compared = the evaluated cloud (masked, raw, ...), reference = the cleaned controlled cloud,
as in the paper: the distance of each of the cloud's points from the reference surface,
summarised by CloudCompare's mean and (population) SD, plus Np and O2S (reference points /
cloud points). Optionally the same against the ground-truth mesh of a generated scene.
A failed registration is a result, not an error: the JSON says ``"status": "NA"`` and why.
"""

from __future__ import annotations

import argparse
import filecmp
import logging
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from subscene.core.atomic import atomic_path, exit_on_sigterm
from subscene.core.errors import InputError
from subscene.core.jsonio import read_json, write_json
from subscene.core.options import add_options, from_args, opt, validate
from subscene.core.plyio import read_ply, write_ply
from subscene.core.threads import thread_count
from subscene.evaluation.c2c import C2COptions, c2c_distances, summarize
from subscene.evaluation.register import (
    RegisterOptions,
    Registration,
    apply_transform,
    limit_open3d_threads,
    register,
)

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvaluateOptions:
    """Evaluation settings (C2C and registration settings are their own stages' options)."""

    register: bool = True
    """register the cloud to the reference first (--no-register: clouds are already aligned)"""
    units: str = opt("mm", choices=("mm", "sfm"))
    """units of both clouds (reported, not converted)"""
    aligned_out: Path | None = None
    """write the registered cloud here (PLY)"""
    distances_out: Path | None = None
    """write per-point distances here (CSV x,y,z,distance in the reference frame)"""
    mesh_samples: int = opt(200_000, min=100)
    """points sampled on the ground-truth mesh to register against it"""
    near_dist: float = opt(1.0, gt=0.0)
    """a point lies on the reference when its C2C distance is at most this (cloud units):
    near_fraction is the share of the cloud's points that do, coverage_fraction the share of
    the reference within this of the cloud - a smeared cloud that still registers shows low
    figures beside its ok"""
    threads: int = opt(0, min=0)
    """CPU threads for KD-tree queries and Open3D (0: all cores)"""
    c2c: C2COptions = opt(factory=C2COptions, cli=False)
    registration: RegisterOptions = opt(factory=RegisterOptions, cli=False)

    def __post_init__(self) -> None:
        validate(self, "evaluate")
        self.c2c.validate()

    def c2c_options(self) -> C2COptions:
        """The C2C settings with this evaluation's threads."""
        return replace(self.c2c, threads=self.threads)

    def registration_options(self) -> RegisterOptions:
        """The registration settings with this evaluation's threads."""
        return replace(self.registration, threads=self.threads)


STATS = ("mean", "sd", "median", "p95", "max", "rms", "n_valid")
# eval.json, every key always present (null where it does not apply): docs/contracts.md
EVAL_KEYS = ("cloud", "reference", "status", "reason", "units", "n_points", "n_reference", "o2s",
             "model", "k", "radius", "max_dist", "registration", *STATS,
             "near_dist", "near_fraction", "coverage_fraction",
             "mesh", "status_gt", "reason_gt", "registration_gt", *(f"{k}_gt" for k in STATS))


def _stats_keys(prefix: str, s: dict) -> dict:
    return {f"{k}{prefix}": s[k] for k in STATS}


def mesh_distances(points: np.ndarray, mesh_path: Path) -> np.ndarray:
    """Unsigned point-to-triangle distance of each point to a triangle mesh."""
    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(str(mesh_path))
    if len(mesh.triangles) == 0:
        raise InputError(f"{mesh_path}: no triangles (need a triangle mesh PLY/OBJ)")
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    q = o3d.core.Tensor(np.ascontiguousarray(points, dtype=np.float32))
    return scene.compute_distance(q).numpy().astype(np.float64)


def sample_mesh(mesh_path: Path, n: int, seed: int = 0) -> np.ndarray:
    """Area-uniform random points on a triangle mesh (deterministic for a seed)."""
    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(str(mesh_path))
    if len(mesh.triangles) == 0:
        raise InputError(f"{mesh_path}: no triangles (need a triangle mesh PLY/OBJ)")
    v = np.asarray(mesh.vertices)
    tri = v[np.asarray(mesh.triangles)]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(tri), n, p=area / area.sum())
    a, b = rng.random((2, n))
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    t = tri[pick]
    return t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])


def evaluate_arrays(
    cloud: np.ndarray, reference: np.ndarray, options: EvaluateOptions | None = None
) -> tuple[dict, np.ndarray | None, np.ndarray | None]:
    """Metrics for in-memory clouds -> (metrics, aligned cloud or None, distances or None)."""
    opt = options or EvaluateOptions()
    out: dict = {
        "status": "ok", "reason": "", "units": opt.units,
        "n_points": int(len(cloud)), "n_reference": int(len(reference)),
        "o2s": (len(reference) / len(cloud)) if len(cloud) else None,
        "model": opt.c2c.model, "k": opt.c2c.k, "radius": opt.c2c.radius,
        "max_dist": opt.c2c.max_dist,
    }
    if len(cloud) == 0 or len(reference) == 0:
        out.update(status="NA", reason="cloud is empty" if len(cloud) == 0 else "reference is empty")
        return out, None, None
    if opt.register:
        reg = register(cloud, reference, opt.registration_options())
    else:
        reg = Registration("ok", hypothesis="none (--no-register)")
    out["registration"] = reg.to_dict()
    if reg.status != "ok":
        out.update(status="NA", reason=reg.reason)
        return out, None, None
    aligned = apply_transform(cloud, reg.transform)
    d = c2c_distances(aligned, reference, opt.c2c_options())
    out.update(_stats_keys("", summarize(d)))
    back, _ = cKDTree(aligned).query(reference, k=1, workers=thread_count(opt.threads))
    out.update(near_dist=opt.near_dist, near_fraction=float(np.mean(d <= opt.near_dist)),
               coverage_fraction=float(np.mean(back <= opt.near_dist)))
    return out, aligned, d


def evaluate_cloud(
    cloud: Path, reference: Path, out: Path, options: EvaluateOptions | None = None,
    mesh: Path | None = None, reference_report: Path | None = None,
) -> Path:
    """Register ``cloud`` to ``reference``, write metrics JSON to ``out`` and return it.

    With ``mesh``, also against the true mesh. ``reference_report`` (the reference's
    clean.json, when the reference stage registered it to the same mesh) lets that second
    registration start from cloud -> reference -> mesh: one ICP instead of a search.
    """
    opt = options or EvaluateOptions()
    cloud, reference, out = Path(cloud), Path(reference), Path(out)
    xyz, rgb = read_ply(cloud)
    ref, _ = read_ply(reference)
    logger.info("evaluate %s (%d points) against %s (%d points)", cloud, len(xyz), reference, len(ref))
    metrics, aligned, d = evaluate_arrays(xyz, ref, opt)
    metrics = {"cloud": str(cloud), "reference": str(reference), **metrics}
    if aligned is not None and opt.aligned_out:
        write_ply(opt.aligned_out, aligned, rgb)
    if aligned is not None and d is not None and opt.distances_out:
        with atomic_path(Path(opt.distances_out)) as tmp:
            np.savetxt(tmp, np.column_stack([aligned, d]), delimiter=",", fmt="%.6f",
                       header="x,y,z,distance", comments="")
    if mesh is not None:
        metrics["mesh"] = str(mesh)
        init = None
        ref_to_mesh = reference_to_mesh(reference_report, Path(mesh)) if reference_report else None
        if ref_to_mesh is not None and metrics["status"] == "ok":
            init = ref_to_mesh @ np.asarray(metrics["registration"]["transform"])
        metrics.update(mesh_metrics(xyz, Path(mesh), opt, init=init))
    unknown = set(metrics) - set(EVAL_KEYS)
    assert not unknown, f"eval.json keys {unknown} are not in EVAL_KEYS (and docs/contracts.md)"
    write_json(out, {k: metrics.get(k) for k in EVAL_KEYS})
    logger.info("evaluate: %s mean %s sd %s -> %s", metrics["status"], metrics.get("mean"),
                metrics.get("sd"), out)
    return out


def mesh_metrics(xyz: np.ndarray, mesh: Path, opt: EvaluateOptions,
                 init: np.ndarray | None = None) -> dict:
    """The ``*_gt`` keys of eval.json: ``xyz`` registered to the true mesh and its distances.

    ``init`` (cloud -> mesh, e.g. cloud -> reference composed with reference -> mesh) skips
    the search over coarse hypotheses; should its ICP fail, the full search runs.
    """
    mesh = Path(mesh)
    if not mesh.is_file():
        raise InputError(f"ground-truth mesh not found: {mesh}")
    if len(xyz) == 0:
        return {"status_gt": "NA", "reason_gt": "cloud is empty"}
    samples = sample_mesh(mesh, opt.mesh_samples)
    if not opt.register:
        reg = Registration("ok")
    else:
        options = opt.registration_options()
        reg = register(xyz, samples, options, init=init) if init is not None else None
        if reg is None or reg.status != "ok":
            reg = register(xyz, samples, options)
    res: dict = {"registration_gt": reg.to_dict(), "status_gt": reg.status, "reason_gt": reg.reason}
    if reg.status == "ok":
        d = mesh_distances(apply_transform(xyz, reg.transform), mesh)
        res.update(_stats_keys("_gt", summarize(d)))
    return res


def reference_to_mesh(report: Path, mesh: Path) -> np.ndarray | None:
    """The reference -> ``mesh`` transform in a reference's clean.json; None when the report
    has none or measured the reference against another mesh (a mesh in another frame would
    make the composed start wrong, and ICP could settle there)."""
    data = read_json(Path(report), "the reference's clean.json (subscene reference --mesh)")
    reg = data.get("registration_gt") or {}
    if data.get("status_gt") != "ok" or reg.get("transform") is None:
        return None
    theirs = Path(str(data.get("mesh") or ""))
    if not theirs.is_file() or not filecmp.cmp(theirs, mesh, shallow=False):
        logger.info("evaluate: %s measured the reference against %s, not %s; searching the "
                    "registration to the mesh from scratch", report, theirs, mesh)
        return None
    t = np.asarray(reg["transform"], dtype=np.float64)
    if t.shape != (4, 4) or not np.isfinite(t).all():
        raise InputError(f"{report}: registration_gt.transform is not a finite 4x4 matrix")
    return t


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("cloud", type=Path, help="cloud to evaluate (PLY)")
    p.add_argument("--reference", type=Path, required=True, help="reference cloud (PLY)")
    p.add_argument("--out", type=Path, required=True, help="metrics JSON to write")
    p.add_argument("--mesh", type=Path, help="ground-truth mesh: also report mean_gt/sd_gt")
    p.add_argument("--reference-report", type=Path,
                   help="the reference's clean.json: when it registered the reference to the "
                        "same --mesh, this cloud's mesh registration starts from it")
    add_options(p, EvaluateOptions)
    add_options(p, C2COptions, skip=("threads",), group="C2C distance (CloudCompare's)")
    add_options(p, RegisterOptions, group="registration")


def run_cli(args: argparse.Namespace) -> int:
    opt = from_args(EvaluateOptions, args, c2c=from_args(C2COptions, args),
                    registration=from_args(RegisterOptions, args))
    limit_open3d_threads(opt.threads)
    with exit_on_sigterm():
        evaluate_cloud(args.cloud, args.reference, args.out, opt, mesh=args.mesh,
                       reference_report=args.reference_report)
    return 0
