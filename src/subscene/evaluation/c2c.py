"""CloudCompare's cloud-to-cloud (C2C) distance with a local surface model, vectorised.

Definition replicated from CloudCompare (CCLib ``DistanceComputationTools::
computeCellHausdorffDistanceWithLocalModel``, ``Neighbourhood``, ``LocalModel``):

1. for each compared point, find its nearest reference point R (distance ``d_nn``);
2. take the k nearest reference points *of R* (R itself included), or all reference points
   within ``radius`` of R when a radius is given;
3. if there are enough of them (3 for ``ls``, 6 for ``quadric``) and they are not all at R,
   fit the model:
   - ``ls``: least-squares plane through the neighbours' centroid, normal = eigenvector of
     the smallest eigenvalue of their covariance; distance = |(P - G) . n|;
   - ``quadric``: height function Z = a + bX + cY + dX² + eXY + fY² fitted to the centred
     neighbours, where Z is the world axis closest to the plane normal (CloudCompare ≤ 2.12;
     ``quadric_frame="local"`` uses the plane's own frame as newer CCCoreLib does); distance
     = |P_Z - f(P_X, P_Y)| measured along Z. CloudCompare solves the normal equations with an
     early-stopped conjugate gradient from single-precision inputs; that solver is replicated
     (``quadric_solver="cg"``, default) because it is far from exact least squares on some
     neighbourhoods;
4. keep min(d_nn, d_model) (CloudCompare keeps the model only when it brings the point
   closer, so a badly shaped model never adds noise).

With ``max_dist``, points with no reference point within it get ``max_dist`` (as CloudCompare
does). Checked against CloudCompare 2.11.3 (Debian ``cloudcompare``, command line
``-C2C_DIST -MODEL LS|HF KNN k``): mean and SD agree to 1e-6; single points differ only where
the k-th neighbour is tied. Mean and SD are over valid distances, SD the population one (CloudCompare's
``ScalarField::computeMeanAndVariance``).

How it is fast and light (1 M against 1 M points, LS, k = 12: about 3.7 s of CPU for the whole
process, which CloudCompare 2.11 needs about 6 s for): compared points are visited in blocks
along a Z-order curve, so KD-tree queries and reference reads stay in cache and a block's
nearest reference points are few and local; each distinct one gets its model once per block
(1-2 % are fitted twice, at block borders); covariances are one batched matrix product and
the plane normal a closed-form 3x3 eigenvector; blocks run on ``threads`` threads (numpy and
cKDTree release the GIL); memory beyond the two clouds is the tree, the result and a few MB
per thread.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from subscene.core.atomic import atomic_path
from subscene.core.errors import ConfigError, InputError, SubsceneError
from subscene.core.jsonio import json_safe, write_json
from subscene.core.options import add_options, from_args, opt, validate
from subscene.core.plyio import read_ply
from subscene.core.threads import thread_count

logger = logging.getLogger(__name__)

MODELS = ("none", "ls", "quadric")
MIN_SIZE = {"none": 1, "ls": 3, "quadric": 6}


@dataclass(frozen=True)
class C2COptions:
    """How to compute cloud-to-cloud distances."""

    model: str = opt("ls", choices=MODELS)
    """local model of the reference: none (nearest neighbour), ls (plane), quadric"""
    k: int = opt(12, min=1)
    """neighbours of the nearest reference point used to fit the model (itself included)"""
    radius: float | None = opt(None, gt=0.0)
    """use all reference points within this radius instead of k neighbours"""
    max_dist: float | None = opt(None, gt=0.0)
    """points farther than this from the reference get this value (CloudCompare's max dist)"""
    quadric_frame: str = opt("axis", choices=("axis", "local"))
    """axis: height along the world axis nearest the normal (CloudCompare 2.11); local: plane frame"""
    quadric_solver: str = opt("cg", choices=("cg", "exact"))
    """cg: CloudCompare's own conjugate gradient (same stopping rule, float inputs), so results
    match it point by point; exact: exact least squares"""
    chunk: int = opt(8192, min=1)
    """compared points processed at once by one thread (bounds memory: ~1 kB per point)"""
    threads: int = opt(0, min=0)
    """threads (0: all cores this process may use)"""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        validate(self, "c2c")
        if self.radius is None and self.k < MIN_SIZE[self.model]:
            raise ConfigError(f"c2c model {self.model!r} (--model) needs k >= {MIN_SIZE[self.model]} "
                              f"(--k), got {self.k}")


def _as_points(a: np.ndarray, name: str) -> np.ndarray:
    """(N, 3) float array; single precision is kept (no copy of a large compared cloud)."""
    a = np.asarray(a)
    if a.dtype not in (np.float32, np.float64):
        a = a.astype(np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"{name} must be an (N, 3) array of points, got shape {a.shape}")
    if len(a) == 0:
        raise InputError(f"{name} has no points")
    if not (np.isfinite(a.min()) and np.isfinite(a.max())):  # two passes, no (N, 3) temporary
        bad = int((~np.isfinite(a).all(1)).sum())
        raise InputError(f"{name} has {bad} points with NaN or infinite coordinates; drop them first")
    return a


# Bit i of a 10-bit cell index moved to bit 3i: the three axes interleave into a Morton code.
_SPREAD = np.zeros(1024, dtype=np.uint32)
for _bit in range(10):
    _SPREAD |= ((np.arange(1024, dtype=np.uint32) >> _bit) & 1) << (3 * _bit)


def spatial_order(points: np.ndarray) -> np.ndarray:
    """Indices visiting ``points`` along a Z-order curve (1024 cells on the longest side).

    KD-tree queries made in this order touch the same tree nodes and reference points one
    after the other; on 1 M scattered points that makes them 3-5x faster than file order,
    and it keeps each block's nearest reference points local, so few models are fitted twice.
    """
    lo = points.min(0).astype(np.float64)
    span = float((points.max(0) - lo).max())
    scale = 1023.0 / span if span > 0 else 0.0
    code = np.empty(len(points), dtype=np.uint32)
    step = 1 << 16  # blocks keep the float temporaries small
    for s in range(0, len(points), step):
        block = points[s : s + step]
        c = code[s : s + step]
        c[:] = 0
        for axis in range(3):
            cell = np.minimum((block[:, axis] - lo[axis]) * scale, 1023).astype(np.uint32)
            c |= _SPREAD[cell] << axis
    order = np.argsort(code)  # not stable, but deterministic, and 3x faster
    return order.astype(np.int32) if len(points) < 2**31 else order


def c2c_distances(
    compared: np.ndarray,
    reference: np.ndarray,
    options: C2COptions | None = None,
    tree: cKDTree | None = None,
) -> np.ndarray:
    """Distance of every compared point to the reference cloud (NaN where undefined).

    ``tree``: a KD-tree already built on ``reference`` (its own data is used).
    """
    opt = options or C2COptions()
    comp = _as_points(compared, "compared cloud")
    order = spatial_order(comp)  # before the tree: their temporaries never add up
    if tree is None:
        # 32 points a leaf: half the nodes (17 instead of 34 MB on 1 M points), same speed
        tree = cKDTree(np.ascontiguousarray(_as_points(reference, "reference cloud"), dtype=np.float64),
                       leafsize=32)
    ref = tree.data  # float64, shared with the tree (no copy when the caller's was float64)

    ub = np.inf if opt.max_dist is None else float(opt.max_dist)
    dist = np.empty(len(comp), dtype=np.float64)

    def block(start: int) -> None:
        idx = order[start : start + opt.chunk]
        pts = comp[idx].astype(np.float64, copy=False)
        d_nn, i_nn = tree.query(pts, k=1, workers=1, distance_upper_bound=ub)
        found = np.isfinite(d_nn)
        if not found.all():
            d_nn[~found] = np.nan if opt.max_dist is None else ub
        if opt.model != "none" and found.any():
            if not found.all():
                pts, i_nn = pts[found], i_nn[found]
            # one model per distinct nearest reference point: many compared points share one;
            # fitted in the order the curve meets them, which keeps the tree queries local
            centres, first, owner = np.unique(i_nn, return_index=True, return_inverse=True)
            by_first = np.argsort(first)
            rank = np.empty_like(by_first)
            rank[by_first] = np.arange(len(by_first))
            centres, owner = centres[by_first], rank[owner]
            d_model = _model_distances(ref, tree, centres, pts, owner, opt)
            cur = d_nn[found]
            better = d_model < cur  # NaN (no model) compares False
            cur[better] = d_model[better]
            d_nn[found] = cur
        dist[idx] = d_nn

    starts = range(0, len(comp), opt.chunk)
    threads = min(thread_count(opt.threads), len(starts))
    if threads == 1:
        for s in starts:
            block(s)
    else:
        # numpy and cKDTree release the GIL on whole blocks, so threads share the work
        with ThreadPoolExecutor(threads) as pool:
            for _ in pool.map(block, starts):
                pass
    return dist


def _neighbourhoods(
    ref: np.ndarray, tree: cKDTree, centres: np.ndarray, opt: C2COptions
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Neighbour coordinates (M, K, 3), validity mask (M, K) or None when all are valid, and
    whether each neighbourhood reaches beyond its centre (not all points on it)."""
    if opt.radius is None:
        k = min(opt.k, len(ref))
        d, j = tree.query(ref[centres], k=k, workers=1)
        if k == 1:
            d, j = d[:, None], j[:, None]
        return ref[j], None, d[:, -1] > 0  # distances come sorted
    lists = tree.query_ball_point(ref[centres], r=opt.radius, workers=1)
    counts = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
    kmax = int(counts.max(initial=1))
    j = np.zeros((len(lists), kmax), dtype=np.int64)
    mask = np.arange(kmax)[None, :] < counts[:, None]
    j[mask] = np.concatenate([np.asarray(x, dtype=np.int64) for x in lists])
    j[~mask] = centres.repeat(kmax - counts)  # padding, masked out below
    nb = ref[j]
    d2 = ((nb - ref[centres][:, None, :]) ** 2).sum(-1)
    return nb, mask, (np.where(mask, d2, 0.0) > 0).any(1)


def smallest_eigenpairs(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending, (M, 3)) and the smallest one's unit eigenvector (M, 3) of
    symmetric 3x3 matrices, in closed form (a few times faster than ``np.linalg.eigh``).

    Eigenvalues from the trigonometric solution of the characteristic cubic; the eigenvector
    is the longest cross product of two rows of ``cov - lambda_min I`` (they span the plane
    orthogonal to it). Where that is ill-conditioned (two smallest eigenvalues nearly equal,
    the normal of a line-like neighbourhood), LAPACK's answer is used instead.
    """
    a00, a11, a22 = cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2]
    a01, a02, a12 = cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 2]
    q = (a00 + a11 + a22) / 3
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2 * (a01 * a01 + a02 * a02 + a12 * a12)) / 6)
    with np.errstate(divide="ignore", invalid="ignore"):
        det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02)
        phi = np.arccos(np.clip(det / (2 * p**3), -1.0, 1.0)) / 3
    lmax = q + 2 * p * np.cos(phi)
    lmin = q + 2 * p * np.cos(phi + 2 * np.pi / 3)
    evals = np.stack([lmin, 3 * q - lmax - lmin, lmax], 1)
    m00, m11, m22 = a00 - lmin, a11 - lmin, a22 - lmin
    cands = np.stack([
        np.stack([a01 * a12 - a02 * m11, a02 * a01 - m00 * a12, m00 * m11 - a01 * a01], 1),
        np.stack([a01 * m22 - a02 * a12, a02 * a02 - m00 * m22, m00 * a12 - a01 * a02], 1),
        np.stack([m11 * m22 - a12 * a12, a12 * a02 - a01 * m22, a01 * a12 - m11 * a02], 1),
    ])
    norm2 = (cands * cands).sum(2)
    best = norm2.argmax(0)
    rows = np.arange(len(cov))
    vec = cands[best, rows]
    length = np.sqrt(norm2[best, rows])
    spread = evals[:, 2] - evals[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        vec /= length[:, None]
        hard = ~(length > 1e-6 * spread * spread) | ~np.isfinite(vec).all(1)
    if hard.any():
        w, v = np.linalg.eigh(cov[hard])
        evals[hard], vec[hard] = w, v[:, :, 0]
    return evals, vec


def _model_distances(
    ref: np.ndarray,
    tree: cKDTree,
    centres: np.ndarray,
    pts: np.ndarray,
    owner: np.ndarray,
    opt: C2COptions,
) -> np.ndarray:
    """Distance of each point ``pts[i]`` to the model fitted around ``centres[owner[i]]``."""
    nb, mask, ok = _neighbourhoods(ref, tree, centres, opt)
    if mask is None:
        count = np.full(len(nb), float(nb.shape[1]))
        w = None
        g = nb.mean(1)
        # the plane needs only centred coordinates; the quadric also the original ones
        q = np.subtract(nb, g[:, None, :], out=nb if opt.model == "ls" else None)
    else:
        w = mask.astype(np.float64)
        count = w.sum(1)
        g = (nb * w[..., None]).sum(1) / count[:, None]
        q = (nb - g[:, None, :]) * w[..., None]
    ok &= count >= MIN_SIZE[opt.model]
    cov = np.matmul(q.transpose(0, 2, 1), q) / count[:, None, None]
    evals, normal = smallest_eigenpairs(cov)
    # CloudCompare fits a plane through exactly three points by cross product and gives up
    # when they are collinear; the covariance's null space is then not a plane normal.
    ok &= ~((count == 3) & (evals[:, 1] <= 1e-12 * np.maximum(evals[:, 2], 1e-300)))

    p = pts - g[owner]
    if opt.model == "ls":
        d = np.abs(np.einsum("ij,ij->i", p, normal[owner]))
    else:
        if w is None:
            w = np.ones(nb.shape[:2])
        if opt.quadric_frame == "axis" and opt.quadric_solver == "cg":
            coef, axes, okq = _fit_quadric_cc(nb, g, w, normal)
        else:
            coef, axes, okq = _fit_quadric(q, w, normal, opt.quadric_frame)
        ok &= okq
        if opt.quadric_frame == "axis":
            lx = np.take_along_axis(p, axes[owner, 0:1], 1)[:, 0]
            ly = np.take_along_axis(p, axes[owner, 1:2], 1)[:, 0]
            lz = np.take_along_axis(p, axes[owner, 2:3], 1)[:, 0]
        else:
            loc = np.einsum("nij,nj->ni", axes[owner], p)
            lx, ly, lz = loc[:, 0], loc[:, 1], loc[:, 2]
        c = coef[owner]
        z = c[:, 0] + c[:, 1] * lx + c[:, 2] * ly + c[:, 3] * lx * lx + c[:, 4] * lx * ly + c[:, 5] * ly * ly
        d = np.abs(lz - z)
    d[~ok[owner]] = np.nan
    return d


def _height_axes(normal: np.ndarray) -> np.ndarray:
    """CloudCompare 2.11's height-function axes (X, Y, Z): Z = the normal's largest component."""
    n2 = normal**2
    axes = np.tile(np.array([0, 1, 2]), (len(normal), 1))
    x_up = (n2[:, 0] > n2[:, 1]) & (n2[:, 0] > n2[:, 2])
    y_up = (n2[:, 0] <= n2[:, 1]) & (n2[:, 1] > n2[:, 2])
    axes[x_up] = (1, 2, 0)
    axes[y_up] = (2, 0, 1)
    return axes


def _fit_quadric_cc(
    nb: np.ndarray, g: np.ndarray, w: np.ndarray, normal: np.ndarray, max_iter: int = 1500
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Height function solved the way CloudCompare 2.11 does (``Neighbourhood::computeQuadric``).

    CloudCompare builds the normal equations from single-precision centred coordinates and
    stops its conjugate gradient once the mean squared residual of the normal equations drops
    below 1e-8 of the largest squared coordinate, starting from the plane. The result is not
    the exact least-squares quadric, and it differs from it by up to ~1e-2 of the point spacing
    on some points, so it is replicated here step by step.
    """
    f4 = np.float32
    axes = _height_axes(normal)
    k = nb.shape[1]
    q32 = (nb.astype(f4) - g.astype(f4)[:, None, :]) * w[..., None].astype(f4)
    loc = np.take_along_axis(q32, axes[:, None, :].repeat(k, 1), 2)
    x, y, z = loc[..., 0], loc[..., 1], loc[..., 2]
    design = np.stack([w.astype(f4), x, y, x * x, x * y, y * y], -1).astype(np.float64)
    ata = np.einsum("mki,mkj->mij", design, design)
    atb = np.einsum("mki,mk->mi", design, z.astype(np.float64))
    lmax2 = np.maximum.reduce([(x * x).max(1), (y * y).max(1), (z * z).max(1)]).astype(np.float64)
    thr = lmax2 * 1.0e-8
    n32 = normal.astype(f4)
    nx = np.take_along_axis(n32, axes[:, 0:1], 1)[:, 0]
    ny = np.take_along_axis(n32, axes[:, 1:2], 1)[:, 0]
    nz = np.take_along_axis(n32, axes[:, 2:3], 1)[:, 0]
    sol = np.zeros((len(nb), 6))
    with np.errstate(divide="ignore", invalid="ignore"):
        sol[:, 1] = (-nx / nz).astype(np.float64)
        sol[:, 2] = (-ny / nz).astype(np.float64)
    sol[(sol[:, 1] == 0) & (sol[:, 2] == 0), 0] = 1.0
    gn = np.einsum("mij,mj->mi", ata, sol) - atb
    hn = gn.copy()
    active = np.arange(len(nb))
    for _ in range(max_iter):
        if len(active) == 0:
            break
        a, h, gr, xs = ata[active], hn[active], gn[active], sol[active]
        u = np.einsum("mij,mj->mi", a, h)
        d, e, f = (h * gr).sum(1), (h * u).sum(1), (gr * gr).sum(1)
        with np.errstate(divide="ignore", invalid="ignore"):
            xs = xs - h * (d / e)[:, None]
            gr = np.einsum("mij,mj->mi", a, xs) - atb[active]
            e = (gr * gr).sum(1)
            h = gr + h * (e / f)[:, None]
        sol[active], gn[active], hn[active] = xs, gr, h
        done = (e / 6 < thr[active]) | ~np.isfinite(e)
        active = active[~done]
    coef = sol.astype(f4).astype(np.float64)
    return coef, axes, np.isfinite(coef).all(1)


def _fit_quadric(
    q: np.ndarray, w: np.ndarray, normal: np.ndarray, frame: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares height function per neighbourhood -> (coefficients, axes, ok)."""
    m = len(q)
    if frame == "axis":
        axes = _height_axes(normal)
        loc = np.take_along_axis(q, axes[:, None, :].repeat(q.shape[1], 1), 2)
    else:
        zax = normal / np.linalg.norm(normal, axis=1, keepdims=True)
        yax = np.stack([-zax[:, 1], zax[:, 0], np.zeros(m)], 1)
        small = np.linalg.norm(yax, axis=1) < 0.1
        yax[small] = np.stack([np.zeros(small.sum()), zax[small, 2], -zax[small, 1]], 1)
        xax = np.cross(yax, zax)
        xax /= np.linalg.norm(xax, axis=1, keepdims=True)
        yax = np.cross(zax, xax)
        axes = np.stack([xax, yax, zax], 1)  # rows: local X, Y, Z
        loc = np.einsum("mij,mkj->mki", axes, q)
    x, y, z = loc[..., 0], loc[..., 1], loc[..., 2]
    # Scale coordinates so the 6x6 normal equations stay well conditioned at any unit.
    s = np.sqrt((w * (x * x + y * y)).sum(1) / w.sum(1))
    s = np.where(s > 0, s, 1.0)[:, None]
    xs, ys = x / s, y / s
    design = np.stack([np.ones_like(xs), xs, ys, xs * xs, xs * ys, ys * ys], -1) * w[..., None]
    ata = np.einsum("mki,mkj->mij", design, design)
    atb = np.einsum("mki,mk->mi", design, z * w)
    ok = np.ones(m, dtype=bool)
    try:
        sol = np.linalg.solve(ata, atb[..., None])[..., 0]
    except np.linalg.LinAlgError:
        sol = np.einsum("mij,mj->mi", np.linalg.pinv(ata, hermitian=True), atb)
    ok &= np.isfinite(sol).all(1)
    s = s[:, 0]
    coef = sol / np.stack([np.ones_like(s), s, s, s * s, s * s, s * s], 1)
    return np.nan_to_num(coef), axes, ok


def summarize(distances: np.ndarray) -> dict[str, float | int]:
    """CloudCompare-style statistics: mean and population SD of the valid distances."""
    d = np.asarray(distances, dtype=np.float64)
    d = d[np.isfinite(d)]
    if len(d) == 0:
        return {"n_valid": 0, "mean": float("nan"), "sd": float("nan"), "median": float("nan"),
                "p95": float("nan"), "max": float("nan"), "rms": float("nan")}
    return {
        "n_valid": int(len(d)),
        "mean": float(d.mean()),
        "sd": float(d.std(ddof=0)),
        "median": float(np.median(d)),
        "p95": float(np.percentile(d, 95)),
        "max": float(d.max()),
        "rms": float(np.sqrt((d * d).mean())),
    }


def read_cloud(path: Path) -> np.ndarray:
    """A PLY's points, kept in single precision when that is exact (PLY float: half the memory)."""
    xyz, _ = read_ply(path)
    single = xyz.astype(np.float32)
    return single if np.array_equal(single, xyz) else xyz


def c2c_files(
    compared: Path, reference: Path, options: C2COptions | None = None,
    out: Path | None = None, distances_out: Path | None = None,
) -> dict:
    """C2C of two PLY files -> summary (also written to ``out`` as JSON when given).

    ``distances_out``: per-point distances as a float64 ``.npy`` in the compared file's point
    order (NaN where undefined).
    """
    opt = options or C2COptions()
    comp = read_cloud(Path(compared))
    ref, _ = read_ply(reference)
    logger.info("c2c %s (%d points) against %s (%d points), model %s k %d",
                compared, len(comp), reference, len(ref), opt.model, opt.k)
    n_comp, n_ref = len(comp), len(ref)
    d = c2c_distances(comp, ref, opt)
    del comp, ref
    if distances_out is not None:
        with atomic_path(Path(distances_out)) as tmp:
            with tmp.open("wb") as fh:
                np.save(fh, d)
    summary = {"compared": str(compared), "reference": str(reference), "n_points": n_comp,
               "n_reference": n_ref, "model": opt.model, "k": opt.k, "radius": opt.radius,
               "max_dist": opt.max_dist, **summarize(d)}
    if out is not None:
        write_json(out, summary)
    return summary


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("compared", type=Path, help="cloud whose points are measured (PLY)")
    p.add_argument("reference", type=Path, help="reference cloud (PLY)")
    p.add_argument("--out", type=Path, help="summary JSON to write (default: print it)")
    p.add_argument("--distances-out", type=Path,
                   help="per-point distances, float64 .npy in the compared cloud's order (NaN: none)")
    add_options(p, C2COptions)


def run_cli(args: argparse.Namespace) -> int:
    summary = c2c_files(args.compared, args.reference, from_args(C2COptions, args),
                        out=args.out, distances_out=args.distances_out)
    if args.out is None:
        print(json.dumps(json_safe(summary)))
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m subscene.evaluation.c2c COMPARED REFERENCE``: the distances alone, as
    CloudCompare's ``-C2C_DIST`` computes them (what ``bench/bench_c2c.py --compare`` times)."""
    parser = argparse.ArgumentParser(
        prog="python -m subscene.evaluation.c2c",
        description="C2C distances of a compared cloud to a reference cloud, as CloudCompare's -C2C_DIST")
    configure_parser(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return run_cli(args)
    except SubsceneError as exc:
        print(f"c2c: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
