"""C2C distances against a brute-force (loop, no KD-tree) implementation of the definition."""

from __future__ import annotations

import numpy as np
import pytest

from subscene.core.errors import ConfigError
from subscene.evaluation.c2c import C2COptions, c2c_distances, summarize


def _brute(comp: np.ndarray, ref: np.ndarray, model: str, k: int, frame: str = "axis") -> np.ndarray:
    out = np.empty(len(comp))
    for i, p in enumerate(comp):
        dd = np.linalg.norm(ref - p, axis=1)
        j = int(np.argmin(dd))
        d_nn = dd[j]
        if model == "none":
            out[i] = d_nn
            continue
        dr = np.linalg.norm(ref - ref[j], axis=1)
        nb = ref[np.argsort(dr)[:k]]
        g = nb.mean(0)
        _, _, vt = np.linalg.svd(nb - g)
        n = vt[2]
        if model == "ls":
            d_m = abs(np.dot(p - g, n))
        else:
            if frame == "axis":
                n2 = n**2
                if n2[0] > n2[1]:
                    ax = (1, 2, 0) if n2[0] > n2[2] else (0, 1, 2)
                else:
                    ax = (2, 0, 1) if n2[1] > n2[2] else (0, 1, 2)
                loc = (nb - g)[:, ax]
                pl = (p - g)[list(ax)]
            else:
                z = n / np.linalg.norm(n)
                y = np.array([-z[1], z[0], 0.0])
                if np.linalg.norm(y) < 0.1:
                    y = np.array([0.0, z[2], -z[1]])
                x = np.cross(y, z)
                x /= np.linalg.norm(x)
                y = np.cross(z, x)
                r = np.stack([x, y, z])
                loc = (nb - g) @ r.T
                pl = r @ (p - g)
            x, y = loc[:, 0], loc[:, 1]
            a = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], 1)
            c, *_ = np.linalg.lstsq(a, loc[:, 2], rcond=None)
            zx = c @ np.array([1, pl[0], pl[1], pl[0] ** 2, pl[0] * pl[1], pl[1] ** 2])
            d_m = abs(pl[2] - zx)
        out[i] = min(d_nn, d_m)
    return out


def _surface(n: int, rng: np.random.Generator, noise: float = 0.02) -> np.ndarray:
    """Noisy curved patch, tilted so that no world axis is special."""
    xy = rng.uniform(-5, 5, (n, 2))
    z = 0.05 * xy[:, 0] ** 2 - 0.03 * xy[:, 0] * xy[:, 1] + 0.2 * np.sin(xy[:, 1])
    pts = np.column_stack([xy, z + rng.normal(0, noise, n)])
    a, b = 0.7, -0.4
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    return pts @ (ry @ rx).T


@pytest.mark.parametrize("model", ["none", "ls", "quadric"])
@pytest.mark.parametrize("k", [6, 12])
def test_matches_brute_force(model: str, k: int) -> None:
    rng = np.random.default_rng(1 + k)
    ref = _surface(600, rng)
    comp = _surface(300, rng, noise=0.1) + rng.normal(0, 0.05, (300, 3))
    if model == "ls" and k == 6:
        comp = comp[:150]
    got = c2c_distances(comp, ref, C2COptions(model=model, k=k, chunk=97, quadric_solver="exact"))
    want = _brute(comp, ref, model, k)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_local_frame_quadric_matches_brute_force() -> None:
    rng = np.random.default_rng(5)
    ref = _surface(500, rng)
    comp = _surface(200, rng, noise=0.1)
    got = c2c_distances(comp, ref, C2COptions(model="quadric", k=12, quadric_frame="local"))
    np.testing.assert_allclose(got, _brute(comp, ref, "quadric", 12, "local"), atol=1e-9)


def test_plane_offsets_are_exact() -> None:
    g = np.linspace(0, 10, 41)
    ref = np.array([(x, y, 0.0) for x in g for y in g])
    rng = np.random.default_rng(0)
    h = rng.uniform(-1, 1, 500)
    comp = np.column_stack([rng.uniform(2, 8, (500, 2)), h])
    d_ls = c2c_distances(comp, ref, C2COptions(model="ls"))
    np.testing.assert_allclose(d_ls, np.abs(h), atol=1e-12)
    d_nn = c2c_distances(comp, ref, C2COptions(model="none"))
    assert (d_nn >= np.abs(h) - 1e-12).all() and (d_nn > np.abs(h) + 1e-3).any()
    s = summarize(d_ls)
    assert s["mean"] == pytest.approx(np.abs(h).mean())
    assert s["sd"] == pytest.approx(np.abs(h).std(ddof=0))  # population SD, as CloudCompare


def test_sphere_quadric_beats_plane_and_nn() -> None:
    n = 20000
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5**0.5) * i
    unit = np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])
    ref = 10 * unit
    rng = np.random.default_rng(3)
    dirs = rng.normal(size=(2000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    def err(r: float, model: str, frame: str = "axis") -> float:
        opt = C2COptions(model=model, k=12, quadric_frame=frame)
        return float(np.abs(c2c_distances(r * dirs, ref, opt) - abs(r - 10)).mean())

    # points on the surface: the quadric follows the curvature, the plane and NN do not
    assert err(10, "quadric") < 1e-4 < err(10, "ls") < err(10, "none")
    # off the surface, the 2.11 height function measures along a world axis (not the
    # normal), so it overestimates; the plane-frame quadric measures (nearly) the normal
    assert err(10.3, "quadric", "local") < 1e-4
    d_axis = c2c_distances(10.3 * dirs, ref, C2COptions(model="quadric", k=12))
    assert (d_axis > 0.3 - 1e-3).all()


def test_max_dist_and_validation() -> None:
    ref = np.zeros((10, 3)) + np.arange(10)[:, None] * [1, 0, 0]
    comp = np.array([[0.0, 0.1, 0.0], [0.0, 50.0, 0.0]])
    d = c2c_distances(comp, ref, C2COptions(model="none", max_dist=5.0))
    assert d[0] == pytest.approx(0.1) and d[1] == 5.0
    # collinear reference: the plane is undefined, so the nearest-neighbour distance stays
    d = c2c_distances(comp, ref, C2COptions(model="ls", k=3))
    assert d[0] == pytest.approx(0.1)
    with pytest.raises(ConfigError):
        C2COptions(model="quadric", k=5).validate()
    with pytest.raises(ConfigError):
        C2COptions(model="spline").validate()


def test_radius_search_equals_knn_when_sets_agree() -> None:
    g = np.linspace(0, 4, 9)
    ref = np.array([(x, y, 0.01 * x * y) for x in g for y in g])
    comp = ref[40:41] + [[0.1, 0.2, 0.3]]
    # radius 0.75 around the centre grid point (spacing 0.5): the point, 4 edge and 4 diagonal neighbours
    d_r = c2c_distances(comp, ref, C2COptions(model="ls", radius=0.75))
    d_k = c2c_distances(comp, ref, C2COptions(model="ls", k=9))
    np.testing.assert_allclose(d_r, d_k, atol=1e-12)


# CloudCompare 2.11.3 (Debian), `CloudCompare -SILENT -O comp.ply -O ref.ply -C2C_DIST
# [-MODEL LS|HF KNN k]`, per-point distances saved as ASC: mean, population SD, d[0], d[500].
CLOUDCOMPARE_2_11 = [
    ("none", 8, 0.2814613, 0.1254580, 0.1684058, 0.2797531),
    ("ls", 8, 0.1734594, 0.1322781, 0.0411022, 0.0638032),
    ("quadric", 8, 0.1952054, 0.1406870, 0.1370470, 0.0049563),
    ("ls", 12, 0.1735648, 0.1326009, 0.0718254, 0.0695293),
    ("quadric", 12, 0.1924691, 0.1406303, 0.0541609, 0.0865691),
]


def _cc_fixture() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(2026)

    def wavy(n: int, noise: float) -> np.ndarray:
        xy = rng.uniform(-10, 10, (n, 2))
        z = 2 * np.sin(xy[:, 0] / 3) * np.cos(xy[:, 1] / 4) + 0.05 * xy[:, 0] * xy[:, 1]
        pts = np.column_stack([xy, z + rng.normal(0, noise, n)])
        return pts.astype(np.float32).astype(np.float64)  # as CloudCompare read them (PLY float)

    ref = wavy(3000, 0.02)
    return wavy(1000, 0.25), ref


@pytest.mark.parametrize("model,k,mean,sd,d0,d500", CLOUDCOMPARE_2_11)
def test_matches_recorded_cloudcompare(model, k, mean, sd, d0, d500) -> None:
    comp, ref = _cc_fixture()
    d = c2c_distances(comp, ref, C2COptions(model=model, k=k))
    s = summarize(d)
    assert s["mean"] == pytest.approx(mean, abs=2e-7) and s["sd"] == pytest.approx(sd, abs=2e-7)
    assert d[0] == pytest.approx(d0, abs=1e-6) and d[500] == pytest.approx(d500, abs=1e-6)


def test_exact_quadric_differs_from_cloudcompare_pointwise() -> None:
    # CloudCompare's early-stopped conjugate gradient is not the least-squares quadric: close
    # on average, far on some points, which is why the default replicates it
    comp, ref = _cc_fixture()
    cg = c2c_distances(comp, ref, C2COptions(model="quadric", k=8))
    ex = c2c_distances(comp, ref, C2COptions(model="quadric", k=8, quadric_solver="exact"))
    assert abs(cg.mean() - ex.mean()) < 1e-3 and np.abs(cg - ex).max() > 0.05


def test_closed_form_eigenpairs_match_lapack() -> None:
    from subscene.evaluation.c2c import smallest_eigenpairs

    rng = np.random.default_rng(7)
    a = rng.normal(size=(500, 3, 5))
    cov = a @ a.transpose(0, 2, 1)
    # degenerate ones: isotropic, a line (two equal smallest), a flat disc, all zero
    u = np.array([1.0, 2.0, -2.0]) / 3
    cov[0], cov[1], cov[2], cov[3] = np.eye(3), np.outer(u, u), np.eye(3) - np.outer(u, u), 0
    w, v = np.linalg.eigh(cov)
    evals, n = smallest_eigenpairs(cov)
    np.testing.assert_allclose(evals, w, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1, atol=1e-12)
    # an eigenvector of the smallest eigenvalue (any one where it is repeated)
    np.testing.assert_allclose(np.einsum("mij,mj->mi", cov, n), w[:, :1] * n, atol=1e-10)
    np.testing.assert_allclose(np.abs((n[4:] * v[4:, :, 0]).sum(1)), 1, atol=1e-10)
    assert abs(n[2] @ u) == pytest.approx(1)


def test_blocks_threads_and_precision_do_not_change_results() -> None:
    rng = np.random.default_rng(11)
    ref = _surface(3000, rng)
    comp = _surface(2000, rng, noise=0.1)
    for model in ("none", "ls", "quadric"):
        one = c2c_distances(comp, ref, C2COptions(model=model, threads=1, chunk=10_000))
        many = c2c_distances(comp, ref, C2COptions(model=model, threads=3, chunk=77))
        np.testing.assert_array_equal(one, many)
    c32, r32 = comp.astype(np.float32), ref.astype(np.float32)
    single = c2c_distances(c32, r32, C2COptions(threads=2, chunk=500))
    double = c2c_distances(c32.astype(np.float64), r32.astype(np.float64), C2COptions())
    np.testing.assert_array_equal(single, double)


def test_spatial_order_is_a_permutation_along_space() -> None:
    from subscene.evaluation.c2c import spatial_order

    rng = np.random.default_rng(2)
    pts = rng.uniform(0, 1, (5000, 3))
    order = spatial_order(pts)
    assert sorted(order.tolist()) == list(range(5000))
    step = np.linalg.norm(np.diff(pts[order], axis=0), axis=1).mean()
    assert step < 0.25 * np.linalg.norm(np.diff(pts, axis=0), axis=1).mean()
    assert sorted(spatial_order(np.zeros((4, 3))).tolist()) == [0, 1, 2, 3]  # no extent


def test_command_line_writes_distances_and_summary(tmp_path) -> None:
    import json

    from subscene.core.plyio import write_ply
    from subscene.evaluation.c2c import main, read_cloud

    comp, ref = _cc_fixture()
    write_ply(tmp_path / "c.ply", comp)
    write_ply(tmp_path / "r.ply", ref)
    rc = main([str(tmp_path / "c.ply"), str(tmp_path / "r.ply"), "--k", "8", "--threads", "1",
               "--out", str(tmp_path / "s.json"), "--distances-out", str(tmp_path / "d.npy")])
    assert rc == 0
    d = np.load(tmp_path / "d.npy")
    np.testing.assert_array_equal(d, c2c_distances(comp, ref, C2COptions(k=8)))
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["mean"] == pytest.approx(CLOUDCOMPARE_2_11[1][2], abs=2e-7) and s["n_points"] == 1000
    assert read_cloud(tmp_path / "c.ply").dtype == np.float32  # PLY float: exact in single
    ascii_ply = tmp_path / "a.ply"
    ascii_ply.write_text("ply\nformat ascii 1.0\nelement vertex 1\nproperty double x\n"
                         "property double y\nproperty double z\nend_header\n0.1 0.2 0.3\n")
    assert read_cloud(ascii_ply).dtype == np.float64  # not exact in single: kept double
    assert main([str(tmp_path / "missing.ply"), str(tmp_path / "r.ply")]) == 2


def test_options_name_the_flag() -> None:
    with pytest.raises(ConfigError, match="--model"):
        C2COptions(model="plane")
    with pytest.raises(ConfigError, match="--threads"):
        C2COptions(threads=-1)
    with pytest.raises(ConfigError, match="--k"):
        C2COptions(model="ls", k=2)


def test_non_finite_points_are_named() -> None:
    from subscene.core.errors import InputError

    ref = _surface(100, np.random.default_rng(0))
    comp = ref[:5].copy()
    comp[2, 1] = np.nan
    with pytest.raises(InputError, match="compared cloud has 1 points with NaN"):
        c2c_distances(comp, ref)
    with pytest.raises(InputError, match="reference cloud"):
        c2c_distances(ref[:5], np.vstack([ref, [[np.inf, 0, 0]]]))
