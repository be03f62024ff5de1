"""C2C throughput: N compared points against N reference points, per local model.

    .venv/bin/python bench/bench_c2c.py [--n 1000000] [--k 12]
    .venv/bin/python bench/bench_c2c.py --compare COMPARED.ply REFERENCE.ply [--k 12]

Clouds are noisy samples of a wavy surface, like a reconstructed object's skin.
Reports seconds, points/s and peak resident memory (Linux ru_maxrss, whole process).
``--compare`` runs CloudCompare's command line on two PLYs (Debian/Ubuntu package
``cloudcompare``, 2.11.3; headless through QT_QPA_PLATFORM=offscreen) and prints its mean/SD
next to subscene's, with the largest per-point difference.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from subscene.core.plyio import read_ply
from subscene.evaluation.c2c import C2COptions, c2c_distances, summarize


def surface(n: int, rng: np.random.Generator, noise: float) -> np.ndarray:
    xy = rng.uniform(-50, 50, (n, 2))
    z = 5 * np.sin(xy[:, 0] / 8) * np.cos(xy[:, 1] / 11) + rng.normal(0, noise, n)
    return np.column_stack([xy, z])


def compare_with_cloudcompare(comp: Path, ref: Path, k: int) -> None:
    exe = shutil.which("CloudCompare")
    if exe is None:
        raise SystemExit("CloudCompare not found: apt-get install cloudcompare")
    c, _ = read_ply(comp)
    r, _ = read_ply(ref)
    for model, flag in (("none", None), ("ls", "LS"), ("quadric", "HF")):
        with tempfile.TemporaryDirectory() as tmp:
            # CloudCompare saves beside its inputs, so work on copies
            shutil.copy(comp, Path(tmp) / "compared.ply")
            shutil.copy(ref, Path(tmp) / "reference.ply")
            args = [exe, "-SILENT", "-AUTO_SAVE", "OFF", "-C_EXPORT_FMT", "ASC", "-PREC", "9",
                    "-O", "compared.ply", "-O", "reference.ply", "-C2C_DIST"]
            if flag:
                args += ["-MODEL", flag, "KNN", str(k)]
            subprocess.run(args + ["-SAVE_CLOUDS"], cwd=tmp, check=True, capture_output=True,
                           env={**os.environ, "QT_QPA_PLATFORM": "offscreen"}, timeout=3600)
            asc = next(Path(tmp).glob("compared_C2C_DIST*.asc"))
            dcc = np.loadtxt(asc)[:, -1]
        d = c2c_distances(c, r, C2COptions(model=model, k=k))
        s = summarize(d)
        print(json.dumps({"model": model, "k": k, "cc_mean": float(np.nanmean(dcc)),
                          "cc_sd": float(np.nanstd(dcc)), "mean": s["mean"], "sd": s["sd"],
                          "max_point_diff": float(np.nanmax(np.abs(d - dcc)))}), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--k", type=int, default=12)
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("COMPARED", "REFERENCE"))
    args = ap.parse_args()
    if args.compare:
        compare_with_cloudcompare(*args.compare, args.k)
        return
    rng = np.random.default_rng(0)
    ref = surface(args.n, rng, 0.02)
    comp = surface(args.n, rng, 0.2)
    t0 = time.perf_counter()
    tree = cKDTree(ref)
    t_tree = time.perf_counter() - t0
    rows = []
    for model in ("none", "ls", "quadric"):
        t0 = time.perf_counter()
        d = c2c_distances(comp, ref, C2COptions(model=model, k=args.k), tree=tree)
        dt = time.perf_counter() - t0
        s = summarize(d)
        rows.append({"model": model, "k": args.k, "n": args.n, "seconds": round(dt, 2),
                     "points_per_s": round(args.n / dt), "mean": round(s["mean"], 5),
                     "sd": round(s["sd"], 5)})
        print(json.dumps(rows[-1]), flush=True)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"kdtree_build_s": round(t_tree, 2), "peak_rss_mb": round(peak_mb)}))


if __name__ == "__main__":
    main()
