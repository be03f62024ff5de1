"""Where a step of ``subscene train-detector`` goes, and two checkouts' steps side by side.

One run trains ``--steps`` steps of the demo's detector (the five controlled videos of
``results/synth``, the demo's options; any further ``--option value`` pairs are passed on as
TrainOptions fields, e.g. ``--frozen_layers 7``) with the ``subscene`` found on ``PYTHONPATH``
and reports, per training image, the wall and CPU milliseconds of each phase: compositing
(``_batch``), targets, the input tensor, the forward pass, the losses, and the rest of the step
(backward pass, gradient clipping, AdamW). The first two steps (warm-up) and the last (its end
is the final checkpoint) are left out. It times the real loop by wrapping those functions, so it
measures whatever the checkout's loop does:

    PYTHONPATH=src .venv/bin/python bench/bench_train_step.py --steps 12

``--trees A B`` runs that in two checkouts (e.g. worktrees of two commits), alternating A B A B
for ``--rounds`` rounds, and reports the median seconds per step of each and B/A for wall and
CPU time. Seconds from another day or machine say little (other work on a 2-core machine
stretches a step 2-3x); the ratio of runs side by side does:

    .venv/bin/python bench/bench_train_step.py --trees /tmp/wt/base . --rounds 3 --steps 12
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SUBJECTS = ("truck", "car", "airplane", "banana", "broccoli")
PHASES = ("composite", "targets", "tensor", "forward", "loss")


def measure(steps: int, videos: Path, extra: dict) -> dict:
    """Per-phase wall and CPU seconds of ``steps`` training steps: the steps between the third
    and the last call of ``_batch`` (warm-up, and the final checkpoint after the last step,
    are left out)."""
    import subscene.detect.train as T

    marks: list[tuple[float, float]] = []  # wall and CPU clock at each step's start
    spent: dict[str, dict[int, list[float]]] = {k: {} for k in PHASES}  # phase -> step -> [w, c]

    def timed(name: str, fn, mark: bool = False):
        def wrapper(*a, **k):
            if mark:
                marks.append((time.perf_counter(), time.process_time()))
            w, c = time.perf_counter(), time.process_time()
            out = fn(*a, **k)
            acc = spent[name].setdefault(len(marks), [0.0, 0.0])
            acc[0] += time.perf_counter() - w
            acc[1] += time.process_time() - c
            return out
        return wrapper

    T._batch = timed("composite", T._batch, mark=True)
    T.make_targets = timed("targets", T.make_targets)
    T.to_tensor = timed("tensor", T.to_tensor)
    T.Detector.forward = timed("forward", T.Detector.forward)
    T.focal_loss = timed("loss", T.focal_loss)
    T.giou_loss = timed("loss", T.giou_loss)
    T.export_onnx = lambda model, path, size: path  # not part of a step
    controlled = [(s, videos / f"{s}_controlled" / "video.mp4") for s in SUBJECTS]
    opts = T.TrainOptions(**{"time_limit": 0.0, "batch": 16, "seed": 0, "frame_step": 2,
                             **extra, "steps": steps, "checkpoint_every": 10**6,
                             "resume": False})
    with tempfile.TemporaryDirectory() as out:
        T.train_detector(controlled, out, opts)
    timed_steps = range(3, len(marks))  # step k runs from marks[k - 1] to marks[k]
    n = len(timed_steps)
    wall, cpu = marks[-1][0] - marks[2][0], marks[-1][1] - marks[2][1]
    phases = {k: [sum(v.get(i, [0.0, 0.0])[j] for i in timed_steps) for j in (0, 1)]
              for k, v in spent.items()}
    phases["backward+optimiser"] = [wall - sum(v[0] for v in phases.values()),
                                    cpu - sum(v[1] for v in phases.values())]
    return {"steps": n, "batch": opts.batch, "wall_per_step": wall / n, "cpu_per_step": cpu / n,
            "phases": phases}


def table(res: dict) -> str:
    imgs = res["steps"] * res["batch"]
    w_all = sum(v[0] for v in res["phases"].values())
    c_all = sum(v[1] for v in res["phases"].values())
    lines = ["| phase | wall ms/image | share | CPU ms/image | share |", "|---|---|---|---|---|"]
    for k, (w, c) in res["phases"].items():
        lines.append(f"| {k} | {1e3 * w / imgs:.1f} | {100 * w / w_all:.0f} % | "
                     f"{1e3 * c / imgs:.1f} | {100 * c / c_all:.0f} % |")
    return "\n".join(lines) + "\n"


def compare(trees: list[Path], rounds: int, passthrough: list[str]) -> str:
    runs: dict[Path, list[dict]] = {t: [] for t in trees}
    for r in range(rounds):
        for tree in trees:
            env = {**os.environ, "PYTHONPATH": str(tree.resolve() / "src")}
            done = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--json",
                                   *passthrough], env=env, capture_output=True, text=True)
            if done.returncode != 0:
                sys.exit(f"bench_train_step: failed in {tree}:\n{done.stderr[-2000:]}")
            runs[tree].append(json.loads(done.stdout.strip().splitlines()[-1]))
            print(f"round {r + 1}/{rounds} {tree}: {runs[tree][-1]['wall_per_step']:.2f} s "
                  f"wall, {runs[tree][-1]['cpu_per_step']:.2f} s CPU per step", file=sys.stderr)
    med = {t: (statistics.median(x["wall_per_step"] for x in runs[t]),
               statistics.median(x["cpu_per_step"] for x in runs[t])) for t in trees}
    a, b = trees
    return ("| checkout | wall s/step (median) | CPU s/step (median) |\n|---|---|---|\n"
            + "".join(f"| {t} | {med[t][0]:.2f} | {med[t][1]:.2f} |\n" for t in trees)
            + f"\n{b} / {a}: **{med[b][0] / med[a][0]:.2f}x** the wall time, "
              f"**{med[b][1] / med[a][1]:.2f}x** the CPU time per step (median of {rounds} "
              "alternating runs each, this machine, one session)\n")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=12,
                   help="steps per run (default 12; all but the first two and the last are timed)")
    p.add_argument("--videos", type=Path, default=REPO / "results" / "synth",
                   help="folder of the demo's {subject}_controlled/video.mp4 (default results/synth)")
    p.add_argument("--trees", type=Path, nargs=2, metavar=("A", "B"),
                   help="compare two checkouts, alternating (their src/ on PYTHONPATH)")
    p.add_argument("--rounds", type=int, default=3, help="with --trees: runs per checkout")
    p.add_argument("--json", action="store_true", help="print the measurement as JSON")
    args, rest = p.parse_known_args()
    if args.steps < 4:
        p.error("--steps must be at least 4 (the first two and the last are not timed)")
    if args.trees:
        passthrough = ["--steps", str(args.steps), "--videos", str(args.videos.resolve()), *rest]
        print(compare(list(args.trees), args.rounds, passthrough), end="")
        return 0
    if len(rest) % 2:
        p.error(f"options for TrainOptions come in pairs (--field value): {rest}")
    extra = {k.lstrip("-").replace("-", "_"): json.loads(v)
             for k, v in zip(rest[::2], rest[1::2], strict=True)}
    res = measure(args.steps, args.videos, extra)
    print(json.dumps(res) if args.json else table(res) + (
        f"\n{res['wall_per_step']:.2f} s wall, {res['cpu_per_step']:.2f} s CPU per step of "
        f"{res['batch']} images ({res['steps']} steps timed)\n"), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
