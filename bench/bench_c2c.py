"""C2C throughput: N compared points against N reference points, per local model.

    .venv/bin/python bench/bench_c2c.py [--n 1000000] [--k 12]

Clouds are noisy samples of a wavy surface, like a reconstructed object's skin.
Reports seconds, points/s and peak resident memory (Linux ru_maxrss, whole process).
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import numpy as np
from scipy.spatial import cKDTree

from subscene.c2c import C2COptions, c2c_distances, summarize


def surface(n: int, rng: np.random.Generator, noise: float) -> np.ndarray:
    xy = rng.uniform(-50, 50, (n, 2))
    z = 5 * np.sin(xy[:, 0] / 8) * np.cos(xy[:, 1] / 11) + rng.normal(0, noise, n)
    return np.column_stack([xy, z])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--k", type=int, default=12)
    args = ap.parse_args()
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
