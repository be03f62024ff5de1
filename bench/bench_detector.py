"""The trained detector on scenes it never saw: AP50 per class, truck/car confusions, speed.

    .venv/bin/python bench/bench_detector.py --model results/detector [--scenes /tmp/held]
        [--frames 60] [--out /tmp/bench_detector.json] [--speed-frames 40] [--threads 2]

Held-out scenes are generated with scene seeds (backgrounds and placements) and camera
elevations the workflow's demo never uses, the objects' textures are the demo's (seed 0, the
same toys): every subject as ``uncontrolled`` (seed 101, 32 deg) and ``orbit`` (seed 102,
20 deg), and ``multi`` truck+car (seed 103, 15 deg, 960x540). AP50 follows
:mod:`subscene.detect.ap` (mostly hidden or tiny ground-truth boxes ignored). Speed is frames
per second of ``subscene detect`` end to end (decode + network + filtering) at 640x480 and
1280x720 for the trained detector, coco-ssd and motion, on the same generated frames.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

SUBJECTS = ("truck", "car", "airplane", "banana", "broccoli")


def held_out(scenes: Path, frames: int, only: set[str] | None = None) -> dict[str, Path]:
    from subscene.synth import SynthOptions, generate

    plan = {}
    for s in SUBJECTS:
        plan[f"uncontrolled_{s}"] = ("uncontrolled", (s,), 101, 32.0, None)
        plan[f"orbit_{s}"] = ("orbit", (s,), 102, 20.0, None)
    plan["multi"] = ("multi", ("truck", "car"), 103, 15.0, (960, 540))
    out = {}
    for name, (kind, objs, seed, elev, size) in plan.items():
        if only and name not in only:
            continue
        root = scenes / name
        if not (root / "scene.json").is_file():
            w, h = size or (640, 480)
            generate(kind, root, SynthOptions(objects=objs, scene_seed=seed, elevation_deg=elev,
                                              frames=180 if kind == "multi" else frames,
                                              width=w, height=h, log_every=0))
        out[name] = root
    return out


def speed(model: Path, work: Path, n_frames: int, threads: int) -> list[dict]:
    import onnxruntime  # noqa: F401  (imported before timing)

    from subscene.detect import DetectOptions, run_detect
    from subscene.synth import SynthOptions, generate

    rows = []
    for w, h in ((640, 480), (1280, 720)):
        video = work / f"speed_{w}x{h}"
        if not (video / "scene.json").is_file():
            generate("uncontrolled", video, SynthOptions(objects=("car",), frames=n_frames,
                                                         width=w, height=h, scene_seed=104,
                                                         log_every=0))
        for backend, extra in (("trained", {"model": model}), ("coco-ssd", {}), ("motion", {})):
            t0, c0 = time.perf_counter(), time.process_time()
            res = run_detect(video / "video.mp4", work / f"det_{backend}_{w}.txt",
                             DetectOptions(backend=backend, **extra))
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            # CPU ms per frame (all threads, model load included) says what a frame costs
            # on a machine shared with other jobs, where frames/s says little.
            rows.append({"backend": backend, "size": f"{w}x{h}", "frames": res.n_frames,
                         "fps_loop": round(res.fps, 1), "fps_with_load": round(res.n_frames / wall, 1),
                         "cpu_ms_per_frame": round(1000 * cpu / max(1, res.n_frames), 1)})
            logging.info("speed %s", rows[-1])
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True, help="train-detector output folder")
    ap.add_argument("--scenes", type=Path, default=Path("/tmp/bench_detector"))
    ap.add_argument("--frames", type=int, default=60, help="frames per single-object scene")
    ap.add_argument("--speed-frames", type=int, default=40)
    ap.add_argument("--threads", type=int, default=2, help="onnxruntime/torch threads")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--only", default="", help="comma-separated scene names (default all)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_detector.json"))
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    import torch

    torch.set_num_threads(args.threads)
    from subscene.detect import DetectOptions, run_detect
    from subscene.detect.ap import evaluate_detections

    args.scenes.mkdir(parents=True, exist_ok=True)
    result: dict = {"model": str(args.model), "scenes": {}}
    train_info = args.model / "train.json"
    if train_info.is_file():
        info = json.loads(train_info.read_text())
        result["training"] = {k: info.get(k) for k in ("steps", "seconds", "images_per_s",
                                                       "cpu_seconds_this_run", "final_loss")}
    only = {x for x in args.only.split(",") if x}
    for name, root in held_out(args.scenes, args.frames, only).items():
        det = args.scenes / f"{name}.det.txt"
        res = run_detect(root / "video.mp4", det, DetectOptions(backend="trained", model=args.model))
        ev = evaluate_detections(det, root / "gt")
        result["scenes"][name] = {
            "ap50": {c: round(v, 4) for c, v in ev.ap.items() if v == v},
            "n_gt": {c: n for c, n in ev.n_gt.items() if n},
            "false_class": {f"{a}->{b}": n for (a, b), n in ev.confusions.items()},
            "missed": ev.missed, "fps": round(res.fps, 1)}
        logging.info("%s %s", name, result["scenes"][name])
    if not args.no_speed:
        result["speed"] = speed(args.model, args.scenes, args.speed_frames, args.threads)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(markdown(result))


def markdown(result: dict) -> str:
    lines = ["| scene | class | AP50 | gt boxes | wrong class | missed |", "|---|---|---|---|---|---|"]
    for name, r in result["scenes"].items():
        for c, ap in r["ap50"].items():
            if c not in r["n_gt"]:
                continue
            wrong = ", ".join(f"{k} {v}" for k, v in r["false_class"].items() if k.startswith(c + "->"))
            lines.append(f"| {name} | {c} | {ap:.3f} | {r['n_gt'][c]} | {wrong or 0} | "
                         f"{r['missed'].get(c, 0)} |")
    if "speed" in result:
        lines += ["", "| backend | frame size | frames/s (loop) | frames/s (with model load) | "
                      "CPU ms/frame |", "|---|---|---|---|---|"]
        lines += [f"| {r['backend']} | {r['size']} | {r['fps_loop']} | {r['fps_with_load']} | "
                  f"{r['cpu_ms_per_frame']} |" for r in result["speed"]]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
