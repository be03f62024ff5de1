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
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from subscene.core.errors import ConfigError, InputError

logger = logging.getLogger(__name__)

MODELS = ("none", "ls", "quadric")
MIN_SIZE = {"none": 1, "ls": 3, "quadric": 6}


@dataclass
class C2COptions:
    """How to compute cloud-to-cloud distances."""

    model: str = "ls"
    """local model of the reference: none (nearest neighbour), ls (plane), quadric"""
    k: int = 12
    """neighbours of the nearest reference point used to fit the model (itself included)"""
    radius: float | None = None
    """use all reference points within this radius instead of k neighbours"""
    max_dist: float | None = None
    """points farther than this from the reference get this value (CloudCompare's max dist)"""
    quadric_frame: str = "axis"
    """axis: height along the world axis nearest the normal (CloudCompare 2.11); local: plane frame"""
    quadric_solver: str = "cg"
    """cg: CloudCompare's own conjugate gradient (same stopping rule, float inputs), so results
    match it point by point; exact: exact least squares"""
    chunk: int = 100_000
    """reference neighbourhoods processed at once (bounds memory)"""
    workers: int = -1
    """threads for KD-tree queries (-1 = all cores)"""

    def validate(self) -> None:
        if self.model not in MODELS:
            raise ConfigError(f"C2C model must be one of {MODELS}, got {self.model!r}")
        if self.radius is None and self.k < MIN_SIZE[self.model]:
            raise ConfigError(f"C2C model {self.model!r} needs k >= {MIN_SIZE[self.model]}, got {self.k}")
        if self.radius is not None and self.radius <= 0:
            raise ConfigError(f"C2C radius must be > 0, got {self.radius}")
        if self.quadric_solver not in ("cg", "exact"):
            raise ConfigError(f"quadric_solver must be 'cg' or 'exact', got {self.quadric_solver!r}")
        if self.quadric_frame not in ("axis", "local"):
            raise ConfigError(f"quadric_frame must be 'axis' or 'local', got {self.quadric_frame!r}")


def _as_points(a: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"{name} must be an (N, 3) array of points, got shape {a.shape}")
    if len(a) == 0:
        raise InputError(f"{name} has no points")
    return a


def c2c_distances(
    compared: np.ndarray,
    reference: np.ndarray,
    options: C2COptions | None = None,
    tree: cKDTree | None = None,
) -> np.ndarray:
    """Distance of every compared point to the reference cloud (NaN where undefined)."""
    opt = options or C2COptions()
    opt.validate()
    comp = _as_points(compared, "compared cloud")
    ref = _as_points(reference, "reference cloud")
    tree = tree if tree is not None else cKDTree(ref)

    ub = np.inf if opt.max_dist is None else float(opt.max_dist)
    d_nn, i_nn = tree.query(comp, k=1, workers=opt.workers, distance_upper_bound=ub)
    found = np.isfinite(d_nn)
    dist = np.where(found, d_nn, np.nan if opt.max_dist is None else ub)
    if opt.model == "none" or not found.any():
        return dist

    # One model per distinct nearest reference point: many compared points share one.
    idx_found = np.flatnonzero(found)
    uniq, inverse = np.unique(i_nn[found], return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    bounds = np.searchsorted(inverse[order], np.arange(len(uniq) + 1))
    for start in range(0, len(uniq), opt.chunk):
        stop = min(start + opt.chunk, len(uniq))
        members = order[bounds[start] : bounds[stop]]
        gidx = idx_found[members]
        d_model = _model_distances(ref, tree, uniq[start:stop], comp[gidx], inverse[members] - start, opt)
        cur = dist[gidx]
        better = np.isfinite(d_model) & (d_model < cur)
        cur[better] = d_model[better]
        dist[gidx] = cur
    return dist


def _neighbourhoods(
    ref: np.ndarray, tree: cKDTree, centres: np.ndarray, opt: C2COptions
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Neighbour coordinates (M, K, 3), validity mask (M, K) and squared distances to centre."""
    if opt.radius is None:
        k = min(opt.k, len(ref))
        d, j = tree.query(ref[centres], k=k, workers=opt.workers)
        if k == 1:
            d, j = d[:, None], j[:, None]
        mask = np.ones(j.shape, dtype=bool)
        return ref[j], mask, d**2
    lists = tree.query_ball_point(ref[centres], r=opt.radius, workers=opt.workers)
    counts = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
    kmax = int(counts.max(initial=1))
    j = np.zeros((len(lists), kmax), dtype=np.int64)
    mask = np.arange(kmax)[None, :] < counts[:, None]
    j[mask] = np.concatenate([np.asarray(x, dtype=np.int64) for x in lists])
    j[~mask] = centres.repeat(kmax - counts)  # padding, masked out below
    nb = ref[j]
    d2 = ((nb - ref[centres][:, None, :]) ** 2).sum(-1)
    return nb, mask, np.where(mask, d2, 0.0)


def _model_distances(
    ref: np.ndarray,
    tree: cKDTree,
    centres: np.ndarray,
    pts: np.ndarray,
    owner: np.ndarray,
    opt: C2COptions,
) -> np.ndarray:
    """Distance of each point ``pts[i]`` to the model fitted around ``centres[owner[i]]``."""
    nb, mask, d2 = _neighbourhoods(ref, tree, centres, opt)
    w = mask.astype(np.float64)
    count = w.sum(1)
    ok = (count >= MIN_SIZE[opt.model]) & (d2.max(1) > 0)
    g = (nb * w[..., None]).sum(1) / count[:, None]
    q = (nb - g[:, None, :]) * w[..., None]
    cov = np.einsum("mki,mkj->mij", q, q) / count[:, None, None]
    evals, evecs = np.linalg.eigh(cov)
    normal = evecs[:, :, 0]
    # CloudCompare fits a plane through exactly three points by cross product and gives up
    # when they are collinear; the covariance's null space is then not a plane normal.
    ok &= ~((count == 3) & (evals[:, 1] <= 1e-12 * np.maximum(evals[:, 2], 1e-300)))

    p = pts - g[owner]
    if opt.model == "ls":
        d = np.abs((p * normal[owner]).sum(1))
    else:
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
