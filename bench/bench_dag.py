"""How long Snakemake takes to plan a batch: dry runs over sample sheets of N videos.

    .venv/bin/python bench/bench_dag.py [--videos 100 1000] [--objects 2] [--profile]

For each N it writes a sample sheet of N videos in a scratch folder (every source is the same
small file, so the sheet is valid and no video is decoded), pairs them as controlled /
uncontrolled videos of N/2 subjects, and times two dry runs of the default configuration:

  plan        nothing exists yet: the DAG up to the objects checkpoint of every video;
  checkpoint  the tracking outputs and an objects.csv per video (with --objects ok objects)
              exist, so the checkpoint is evaluated and the per-object fan-out (mask,
              reconstruct, scale, reference, evaluate, record, tables) is planned in full.

--profile prints the 25 most expensive functions of the checkpoint run (cProfile, in process).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# Upstream outputs of the checkpoint, oldest first (mtimes increase along the chain).
TRACKING_FILES = ["detections.txt", "detections.labels.csv", "tracks.txt", "tracks.labels.csv",
                  "merged.txt", "merges.csv", "gantt.png", "ids.csv"]


def write_batch(root: Path, n: int, n_objects: int) -> Path:
    """A config, a sample sheet of n videos and one shared source file under root."""
    root.mkdir(parents=True, exist_ok=True)
    source = root / "clip.mp4"
    source.write_bytes(b"\0" * 1024)  # only has to exist: a dry run opens no video
    old = time.time() - 7200  # older than the fake outputs of fake_tracking
    os.utime(source, (old, old))
    rows = ["video\tsource\trole\tsubject\tgt\tmeasurements"]
    for i in range(n):
        role = "controlled" if i % 2 == 0 else "uncontrolled"
        rows.append(f"v{i:05d}\t{source}\t{role}\ts{i // 2:05d}\t\t")
    (root / "samples.tsv").write_text("\n".join(rows) + "\n")
    config = (REPO / "config" / "config.yaml").read_text()
    config, count = re.subn(r"(?m)^samples:.*$", f"samples: {root / 'samples.tsv'}", config)
    if count != 1:
        raise SystemExit("config/config.yaml has no top-level 'samples:' key")
    (root / "config.yaml").write_text(config)
    return root / "config.yaml"


def fake_tracking(root: Path, n: int, n_objects: int) -> None:
    """Tracking outputs and objects.csv of every video, each newer than its inputs."""
    t0 = time.time() - 3600
    header = "object,track_id,first,last,n_frames,status,reason,gt_id,subject,gt_iou\n"
    for i in range(n):
        d = root / "results" / f"v{i:05d}"
        d.mkdir(parents=True, exist_ok=True)
        for k, name in enumerate(TRACKING_FILES):
            p = d / name
            p.write_text("")
            os.utime(p, (t0 + k, t0 + k))
        lines = [f"id{j},{j},1,100,100,ok,,-1,s{i // 2:05d},\n" for j in range(1, n_objects + 1)]
        lines.append(f"id{n_objects + 1},{n_objects + 1},5,9,5,skipped,fewer than 50 frames,-1,,\n")
        p = d / "objects.csv"
        p.write_text(header + "".join(lines))
        os.utime(p, (t0 + 100, t0 + 100))


def snakemake_args(config: Path, root: Path) -> list[str]:
    return ["--snakefile", str(REPO / "Snakefile"), "--directory", str(root),
            "--configfile", str(config), "--cores", "2", "-n", "--quiet", "rules"]


def dry_run(config: Path, root: Path) -> tuple[float, float, dict[str, int]]:
    """Wall and CPU seconds of one dry run in a fresh process, and its planned jobs per rule.

    CPU seconds say more than wall seconds on a machine others load too."""
    cmd = [sys.executable, "-m", "snakemake", *snakemake_args(config, root)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=root)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if res.returncode != 0:
        raise SystemExit(f"dry run failed:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}")
    jobs = {}
    for line in (res.stdout + res.stderr).splitlines():
        m = re.match(r"^(\w+)\s+(\d+)$", line.strip())
        if m and m.group(1) != "total":
            jobs[m.group(1)] = int(m.group(2))
    return wall, cpu, jobs


def profile_in_process(config: Path, root: Path) -> str:
    from snakemake.cli import main as snakemake_main

    prof = cProfile.Profile()
    cwd = os.getcwd()
    os.chdir(root)
    try:
        prof.enable()
        try:
            snakemake_main(snakemake_args(config, root))
        except SystemExit:
            pass
        prof.disable()
    finally:
        os.chdir(cwd)
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("cumulative").print_stats(25)
    return out.getvalue()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--videos", type=int, nargs="+", default=[100, 1000], help="batch sizes")
    ap.add_argument("--objects", type=int, default=1, help="ok objects per video")
    ap.add_argument("--profile", action="store_true", help="cProfile the checkpoint run")
    ap.add_argument("--keep", type=Path, default=None, help="build the batches here and keep them")
    args = ap.parse_args()
    print(f"{'videos':>7} {'stage':>10} {'wall_s':>7} {'cpu_s':>7} {'jobs':>7}  jobs per rule")
    with tempfile.TemporaryDirectory(prefix="bench_dag_") as tmp:
        base = args.keep or Path(tmp)
        for n in args.videos:
            root = base / f"batch{n}"
            config = write_batch(root, n, args.objects)
            for stage in ("plan", "checkpoint"):
                if stage == "checkpoint":
                    fake_tracking(root, n, args.objects)
                wall, cpu, jobs = dry_run(config, root)
                detail = ", ".join(f"{k} {v}" for k, v in sorted(jobs.items()))
                print(f"{n:>7} {stage:>10} {wall:>7.1f} {cpu:>7.1f} {sum(jobs.values()):>7}"
                      f"  {detail}", flush=True)
            if args.profile:
                print(profile_in_process(config, root))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
