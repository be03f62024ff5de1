"""Peak memory of the stages that stream a video, for a short and a long video of one size.

Issue 7: long 4K video must stream with memory flat in its length. This writes a synthetic
1-minute video (default 1080p at 30 fps: a textured wall and a textured square moving over
it and turning) and makes the longer ones (default 10 minutes) by listing its encoded
frames again in the mp4's sample tables (tests/mp4edit.py: no re-encoding, every frame is
still decoded), then runs each stage in a fresh process and records that process's peak
resident memory (``ru_maxrss`` from ``wait4``):

- ``read``: every frame through ``subscene.core.video.iter_frames`` (and the decoded count);
- ``detect``: ``subscene detect --backend motion``;
- ``mask``: ``subscene mask --refine static`` (40 views, background samples over the video)
  of the square, with its true boxes as the track.

Flat means the long video's peak is within a few per cent of the short one's. Run it under
``nice``; writing the minute takes a few minutes, each stage on 10 minutes a few more:

    nice -n 10 python bench/bench_video.py [--size 1920x1080] [--minutes 1,10] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

SQUARE = 0.25  # side of the moving square, as a fraction of the frame height


def square_box(i: int, n: int, w: int, h: int) -> tuple[int, int, int, int]:
    """Left, top, width, height of the square in frame i (0-based): two slow laps a video."""
    s = int(SQUARE * h)
    t = 2 * np.pi * 2 * i / n
    cx = 0.5 * w + 0.3 * w * np.cos(t)
    cy = 0.5 * h + 0.25 * h * np.sin(t)
    return int(cx - s / 2), int(cy - s / 2), s, s


def write_video(path: Path, w: int, h: int, n: int, fps: float) -> None:
    import cv2

    rng = np.random.default_rng(0)
    # Low-frequency texture: cheap to encode, still textured for the difference images.
    wall = cv2.resize(rng.integers(0, 255, (h // 16, w // 16, 3), dtype=np.uint8), (w, h),
                      interpolation=cv2.INTER_LINEAR)
    s = int(SQUARE * h)
    faces = [cv2.resize(rng.integers(0, 255, (8, 8, 3), dtype=np.uint8), (s, s),
                        interpolation=cv2.INTER_NEAREST) for _ in range(8)]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    if not writer.isOpened():
        raise SystemExit(f"cannot write {path}")
    frame = wall.copy()
    prev = None
    for i in range(n):
        if prev is not None:
            x, y, bw, bh = prev
            frame[y:y + bh, x:x + bw] = wall[y:y + bh, x:x + bw]
        x, y, bw, bh = square_box(i, n, w, h)
        frame[y:y + bh, x:x + bw] = faces[(i // 15) % len(faces)]  # it turns: a new face
        prev = (x, y, bw, bh)
        writer.write(frame)
    writer.release()


def write_track(path: Path, w: int, h: int, n: int, period: int) -> None:
    """The square's true boxes; the video repeats every ``period`` frames."""
    lines = []
    for i in range(n):
        x, y, bw, bh = square_box(i % period, period, w, h)
        lines.append(f"{i + 1},1,{x},{y},{bw},{bh},1,-1,-1,-1\n")
    path.write_text("".join(lines))


def child(stage: str, video: Path, work: Path) -> None:
    """Run one stage in this (fresh) process."""
    if stage == "read":
        from subscene.core.video import iter_frames

        n = sum(1 for _ in iter_frames(video))
        print(json.dumps({"frames": n}))
    elif stage == "detect":
        from subscene.detect import DetectOptions, run_detect

        res = run_detect(video, work / f"{video.stem}.det.txt", DetectOptions(backend="motion"))
        print(json.dumps({"frames": res.n_frames, "detections": res.n_detections}))
    elif stage == "mask":
        from subscene.objects.mask import MaskOptions, sample_and_mask

        res = sample_and_mask(video, work / f"{video.stem}.track.txt", 1,
                              work / f"{video.stem}.obj", MaskOptions(refine="static"))
        print(json.dumps({"images": res.n_images}))
    else:
        raise SystemExit(f"unknown stage {stage}")


def measure(stage: str, video: Path, work: Path) -> dict:
    env = dict(os.environ)
    src = Path(__file__).resolve().parents[1] / "src"
    env["PYTHONPATH"] = f"{src}{os.pathsep}{env.get('PYTHONPATH', '')}"
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, __file__, "--child", stage, str(video), str(work)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env)
    assert proc.stdout is not None
    out = proc.stdout.read().decode()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{stage} on {video} failed ({proc.returncode})")
    info = json.loads(out.strip().splitlines()[-1])
    return {"stage": stage, "peak_rss_mib": round(usage.ru_maxrss / 1024, 1),  # KiB on Linux
            "wall_s": round(time.perf_counter() - t0, 1), **info}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", default="1920x1080", help="WIDTHxHEIGHT (default 1920x1080; 3840x2160 for 4K)")
    p.add_argument("--minutes", default="1,10", help="video lengths in whole minutes (default 1,10)")
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--stages", default="read,detect,mask")
    p.add_argument("--out", type=Path, default=Path("benchmarks/bench_video"),
                   help="folder for the videos and the result bench_video.json")
    p.add_argument("--child", nargs=3, metavar=("STAGE", "VIDEO", "WORK"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        child(args.child[0], Path(args.child[1]), Path(args.child[2]))
        return 0
    w, h = (int(v) for v in args.size.lower().split("x"))
    args.out.mkdir(parents=True, exist_ok=True)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from mp4edit import repeat_video

    rows = []
    period = int(round(60 * args.fps))
    base = args.out / f"synthetic_{w}x{h}_1min.mp4"
    if not base.is_file():
        t0 = time.perf_counter()
        write_video(base, w, h, period, args.fps)
        print(f"wrote {base} ({period} frames) in {time.perf_counter() - t0:.0f} s", flush=True)
    for minutes in (int(m) for m in args.minutes.split(",")):
        n = minutes * period
        video = args.out / f"synthetic_{w}x{h}_{minutes}min.mp4"
        if not video.is_file():
            repeat_video(base, video, minutes)
        write_track(args.out / f"{video.stem}.track.txt", w, h, n, period)
        for stage in args.stages.split(","):
            row = {"size": f"{w}x{h}", "minutes": minutes, "n_frames": n,
                   **measure(stage, video, args.out)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    (args.out / "bench_video.json").write_text(json.dumps(rows, indent=1) + "\n")
    print(f"\n{'stage':8} {'minutes':>7} {'frames':>7} {'peak MiB':>9} {'wall s':>7}")
    for r in rows:
        print(f"{r['stage']:8} {r['minutes']:>7g} {r['n_frames']:>7} {r['peak_rss_mib']:>9} "
              f"{r['wall_s']:>7}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
