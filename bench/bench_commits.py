"""Time one command at two commits on this machine, alternating, and report the ratio.

Seconds from another day or another machine say little (the same training runs 2-3x slower on
one 2-core CPU than on another); a ratio measured side by side in one session does. Each
commit is checked out once into a worktree under ``--work``; the command then runs there
``--repeats`` times per commit, A B A B ..., with ``PYTHONPATH`` set to the worktree's ``src``
so that the worktree's code runs (the virtual environment's editable install points at the
main checkout):

    .venv/bin/python bench/bench_commits.py a424939 HEAD -- \\
        .venv/bin/python -m subscene reconstruct /tmp/obj --variant masked --out /tmp/rec --dense none
    .venv/bin/python bench/bench_commits.py a424939 HEAD --repeats 1 -- \\
        .venv/bin/snakemake --cores 2 --configfile .test/config.yaml --forceall -q

The command runs from the worktree's root; a relative program path (``.venv/bin/...``) is taken
from this checkout. Output: per run wall seconds, the median per commit and B/A, as Markdown
(``--out`` writes it to a file too). Nothing else should run on the machine meanwhile.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def worktree(rev: str, work: Path) -> Path:
    """A checkout of ``rev`` under ``work`` (made once, reused while it matches)."""
    sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", rev], check=True,
                         capture_output=True, text=True).stdout.strip()
    path = work / sha[:12]
    if not path.exists():
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(path), sha],
                       check=True, capture_output=True)
    return path


def command_in(tree: Path, command: list[str]) -> list[str]:
    program = command[0]
    if not os.path.isabs(program) and (REPO / program).exists():
        program = str(REPO / program)
    return [program, *command[1:]]


def run_once(tree: Path, command: list[str]) -> float:
    env = {**os.environ, "PYTHONPATH": str(tree / "src")}
    t = time.perf_counter()
    done = subprocess.run(command_in(tree, command), cwd=tree, env=env,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    seconds = time.perf_counter() - t
    if done.returncode != 0:
        sys.exit(f"bench_commits: the command failed in {tree} (exit {done.returncode}):\n"
                 + done.stderr[-2000:])
    return seconds


def report(revs: tuple[str, str], times: dict[str, list[float]]) -> str:
    a, b = revs
    med = {r: statistics.median(times[r]) for r in revs}
    lines = ["| commit | runs (s) | median (s) |", "|---|---|---|"]
    for r in revs:
        lines.append(f"| {r} | {', '.join(f'{t:.1f}' for t in times[r])} | {med[r]:.1f} |")
    lines.append("")
    lines.append(f"{b} / {a}: **{med[b] / med[a]:.2f}x** the wall time (median of "
                 f"{len(times[a])} alternating runs each, this machine, one session)")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                usage="%(prog)s BASE CANDIDATE [options] -- COMMAND ...")
    p.add_argument("base", help="the commit to compare against (A)")
    p.add_argument("candidate", help="the commit measured (B)")
    p.add_argument("--repeats", type=int, default=3, help="runs per commit (default 3)")
    p.add_argument("--work", type=Path, default=Path("/tmp/bench_commits"),
                   help="where the worktrees go (default /tmp/bench_commits)")
    p.add_argument("--out", type=Path, help="also write the Markdown table here")
    argv = list(sys.argv[1:] if argv is None else argv)
    cut = argv.index("--") if "--" in argv else len(argv)
    args, command = p.parse_args(argv[:cut]), argv[cut + 1:]
    if not command:
        p.error("give the command to time after --")
    if args.repeats < 1:
        p.error("--repeats must be at least 1")
    args.work.mkdir(parents=True, exist_ok=True)
    revs = (args.base, args.candidate)
    trees = {r: worktree(r, args.work) for r in revs}
    times: dict[str, list[float]] = {r: [] for r in revs}
    for i in range(args.repeats):
        for r in revs:
            times[r].append(run_once(trees[r], command))
            print(f"run {i + 1}/{args.repeats} {r}: {times[r][-1]:.1f} s", file=sys.stderr)
    text = report(revs, times)
    print(text, end="")
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
