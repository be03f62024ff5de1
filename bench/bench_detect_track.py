"""Throughput (frames/s) and peak memory of each detection backend and of tracking.

    .venv/bin/python bench/bench_detect_track.py [--frames 60] [--kind multi] [--out /tmp/bench_detect_track.json]

Renders a 1280x720 scene with ``subscene.synth`` (or takes ``--video``), then runs every
backend that needs no user files, each in its own subprocess so that the peak resident
memory (``VmHWM``) belongs to that backend alone. Tracking runs on the motion backend's
detections, with and without the appearance embedder. Model loading is timed apart from the
per-frame loop. The onnx row uses a constant tiny model (written like the test's), so it
measures letterboxing + onnxruntime overhead, not a real detector.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _peak_rss_mb() -> float:
    """Peak resident memory of this process.

    ``ru_maxrss`` survives ``execve`` on Linux (a worker would report its parent's peak), so
    read the kernel's per-address-space high-water mark ``VmHWM`` where it exists.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def worker(args: argparse.Namespace) -> dict:
    """Run one stage in this process and return its figures."""
    from subscene.core.video import probe
    from subscene.detect import DetectOptions, get_backend, run_detect

    n_frames = probe(args.video).n_frames
    if args.stage == "detect":
        extra = json.loads(args.options)
        opts = DetectOptions(backend=args.backend, **{k: Path(v) if k in ("model", "config", "detections") else v
                                                       for k, v in extra.items()})
        t0 = time.perf_counter()
        get_backend(opts)  # load cost, measured apart (the run below loads again, warm from cache)
        load_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = run_detect(args.video, args.out, opts)
        wall = time.perf_counter() - t0
        return {"stage": "detect", "backend": args.backend, "frames": res.n_frames,
                "detections": res.n_detections, "load_s": round(load_s, 3),
                "wall_s": round(wall, 3), "fps": round(res.n_frames / wall, 2),
                "loop_fps": round(res.fps, 2), "peak_rss_mb": round(_peak_rss_mb(), 1)}
    from subscene.tracking.track import TrackOptions, run_track

    opts = TrackOptions(appearance=args.backend == "appearance", threads=args.threads)
    t0 = time.perf_counter()
    res = run_track(args.video, args.detections, args.out, opts)
    wall = time.perf_counter() - t0
    return {"stage": "track", "backend": args.backend, "frames": n_frames, "tracks": res.n_tracks,
            "rows": res.n_rows, "wall_s": round(wall, 3), "fps": round(n_frames / wall, 2),
            "loop_fps": round(res.fps, 2), "threads": args.threads,
            "peak_rss_mb": round(_peak_rss_mb(), 1)}


def run_worker(argv: list[str]) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", *argv]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "failed",
                "argv": argv}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--stage", default="detect", help=argparse.SUPPRESS)
    p.add_argument("--backend", default="motion", help=argparse.SUPPRESS)
    p.add_argument("--options", default="{}", help=argparse.SUPPRESS)
    p.add_argument("--detections", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--video", type=Path, help="benchmark this video instead of rendering one")
    p.add_argument("--kind", default="multi", help="synth scene kind (default multi)")
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=720)
    p.add_argument("--threads", type=int, default=1, help="torch threads for the embedder")
    p.add_argument("--out", type=Path, default=Path(tempfile.gettempdir()) / "bench_detect_track.json")
    args = p.parse_args()

    if args.worker:
        logging.basicConfig(level=logging.WARNING)
        print(json.dumps(worker(args)))
        return 0

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    work = Path(tempfile.mkdtemp(prefix="bench_dt_"))
    video = args.video
    if video is None:
        from subscene.synth import SynthOptions, generate

        t0 = time.perf_counter()
        video = generate(args.kind, work / "scene", SynthOptions(
            frames=args.frames, width=args.width, height=args.height)).video
        logging.info("rendered %s (%d frames, %.1f s)", video, args.frames, time.perf_counter() - t0)

    from subscene.detect.coco_ssd import bundled_model_files

    sys.path.insert(0, str(ROOT / "tests"))
    import numpy as np
    from support.onnx_models import constant_detector_onnx

    raw = np.zeros((1, 84, 8400), np.float32)  # YOLOv8n-sized raw head, nothing above threshold
    onnx_model = constant_detector_onnx(work / "const640.onnx", raw, input_hw=(640, 640))
    graph, config = bundled_model_files()
    motion_det = work / "det_motion.txt"
    jobs = [
        ("motion", {}, motion_det),
        ("coco-ssd", {}, work / "det_coco.txt"),
        ("tf-zoo", {"model": str(graph), "config": str(config)}, work / "det_tfzoo.txt"),
        ("onnx", {"model": str(onnx_model)}, work / "det_onnx.txt"),
        ("file", {"detections": str(motion_det)}, work / "det_file.txt"),
    ]
    rows = []
    for backend, extra, out in jobs:
        logging.info("detect: %s …", backend)
        rows.append(run_worker(["--stage", "detect", "--backend", backend, "--options", json.dumps(extra),
                                "--video", str(video), "--out", str(out)]))
    for mode in ("appearance", "no-appearance"):
        logging.info("track: %s …", mode)
        rows.append(run_worker(["--stage", "track", "--backend", mode, "--video", str(video),
                                "--detections", str(motion_det), "--threads", str(args.threads),
                                "--out", str(work / f"tracks_{mode}.txt")]))

    from subscene.core.video import probe

    info = probe(video)
    result = {"video": str(video), "width": info.width, "height": info.height,
              "frames": info.n_frames, "cpu_count": os.cpu_count(), "rows": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"\n{info.width}x{info.height}, {info.n_frames} frames, {os.cpu_count()} CPUs")
    print(f"{'stage':7} {'backend':14} {'frames/s':>9} {'loop f/s':>9} {'load s':>7} {'boxes':>6} {'peak RSS MB':>12}")
    for r in rows:
        if "error" in r:
            print(f"error: {r['argv'][1]} {r['argv'][3]}: {r['error']}")
            continue
        boxes = r.get("detections", r.get("rows", ""))
        print(f"{r['stage']:7} {r['backend']:14} {r['fps']:9.2f} {r['loop_fps']:9.2f} "
              f"{r.get('load_s', float('nan')):7.2f} {boxes:>6} {r['peak_rss_mb']:12.1f}")
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
