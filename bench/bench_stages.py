"""Time and peak memory per workflow stage, from the `benchmark:` files of a finished run.

    .venv/bin/python bench/bench_stages.py [--workdir .] [--out stages.csv]

Run `make run` (or any snakemake run) first; every rule writes benchmarks/<rule>/….tsv with
wall seconds, CPU seconds and max RSS. This script sums them per rule (the stage) and prints a
table: jobs, total and mean wall seconds, max RSS in MB.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd


def collect(workdir: Path) -> pd.DataFrame:
    rows = []
    for tsv in sorted((workdir / "benchmarks").rglob("*.tsv")):
        rel = tsv.relative_to(workdir / "benchmarks")
        stage = rel.parts[0] if len(rel.parts) > 1 else tsv.stem
        df = pd.read_csv(tsv, sep="\t")
        if df.empty:
            continue
        r = df.iloc[-1]
        rows.append({"stage": stage, "job": str(tsv.relative_to(workdir / "benchmarks")),
                     "s": float(r["s"]), "cpu_time": float(r.get("cpu_time", float("nan"))),
                     "max_rss_mb": float(r.get("max_rss", float("nan")))})
    return pd.DataFrame(rows)


def summarise(jobs: pd.DataFrame) -> pd.DataFrame:
    g = jobs.groupby("stage")
    out = pd.DataFrame({
        "jobs": g.size(), "total_s": g["s"].sum(), "mean_s": g["s"].mean(),
        "max_s": g["s"].max(), "cpu_s": g["cpu_time"].sum(), "max_rss_mb": g["max_rss_mb"].max(),
    }).sort_values("total_s", ascending=False)
    out.loc["ALL"] = [out["jobs"].sum(), out["total_s"].sum(), float("nan"), out["max_s"].max(),
                      out["cpu_s"].sum(), out["max_rss_mb"].max()]
    return out.round(2)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", type=Path, default=Path("."), help="snakemake working directory")
    ap.add_argument("--out", type=Path, default=None, help="also write the per-stage CSV here")
    args = ap.parse_args()
    jobs = collect(args.workdir)
    if jobs.empty:
        raise SystemExit(f"no benchmark files under {args.workdir / 'benchmarks'}: run the workflow first")
    table = summarise(jobs)
    print(table.to_string())
    if args.out:
        table.to_csv(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
