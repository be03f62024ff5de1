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

``--heldout tuning|test`` measures instead the scenes of one half of ``bench/heldout_scenes.py``
(uncontrolled, orbit and multi; choose settings on ``tuning``, report ``test``), rendered small:
single-object scenes at 320x240 (what the 320x240 input sees of a 640x480 video) and multi at
640x360. Besides AP50 per scene and class it pools every scene of the half into AP50 per class
and object size, the size being the ground-truth box's longer side in network-input pixels
(x2 for a 640x480 video, x4 for 1280x720). In a size bin the other sizes' ground truth is
ignored, and so are detections whose longer side is more than 1.25x outside the bin.

    .venv/bin/python bench/bench_detector.py --model /work/det/detector --heldout tuning \
        --scenes /tmp/heldout_small --no-speed --out /tmp/baseline_tuning.json
    .venv/bin/python bench/bench_detector.py --compare /tmp/baseline_tuning.json /tmp/candidate_tuning.json
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import pandas as pd

SUBJECTS = ("truck", "car", "airplane", "banana", "broccoli")
INPUT = (320, 240)  # the demo detector's input: sizes are measured in its pixels
SIZE_BINS = ((0, 24), (24, 48), (48, 96), (96, 10_000))  # longer side, input pixels
SMALL = {"multi": (640, 360)}  # small renders; every other kind 320x240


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


def heldout(scenes: Path, half: str, frames: int, multi_frames: int) -> dict[str, Path]:
    """The scenes of one half of bench/heldout_scenes.py, generated small under ``scenes``."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from heldout_scenes import scenes as half_scenes

    from subscene.synth import SynthOptions, generate

    out = {}
    for sc in half_scenes(half):
        root = scenes / sc.name
        if not (root / "scene.json").is_file():
            w, h = SMALL.get(sc.kind, (320, 240))
            o = sc.options
            generate(sc.kind, root, SynthOptions(
                objects=sc.objects, seed=sc.texture_seed, scene_seed=sc.scene_seed,
                elevation_deg=o.get("elevation"), fill=o.get("fill", 0.5),
                revolutions=o.get("revolutions", 1.0), width=w, height=h, log_every=0,
                frames=multi_frames if sc.kind == "multi" else frames))
        out[sc.name] = root
    return out


def _gt_rows(gt_dir: Path) -> tuple[pd.DataFrame, dict[str, str]]:
    gt = pd.read_csv(gt_dir / "gt.txt", header=None)
    return gt, {k: (v["name"] if isinstance(v, dict) else v)
                for k, v in json.loads((gt_dir / "objects.json").read_text()).items()}


def _det_rows(det: Path) -> pd.DataFrame:
    """Detections with their labels, one row each (the sidecar is keyed by frame and rank)."""
    d = pd.read_csv(det, header=None)
    d["rank"] = d.groupby(0).cumcount()
    lab = pd.read_csv(det.with_name(det.name.removesuffix(".txt") + ".labels.csv"))
    return d.merge(lab, left_on=[0, "rank"], right_on=["frame", "det"], how="left")


def pooled_by_size(runs: list[tuple[Path, Path, float]], work: Path) -> dict[str, dict[str, float]]:
    """AP50 per size bin and class over every (detections, gt folder, input scale) run: the
    runs become one long video (frames and IDs offset), one evaluation per bin."""
    from subscene.detect.ap import evaluate_detections

    gts, dets, names = [], [], {}
    for k, (det, gt_dir, scale) in enumerate(runs):
        gt, objs = _gt_rows(gt_dir)
        gt[0] += 100_000 * k
        gt[1] += 1000 * k
        gt["side"] = gt[[4, 5]].max(axis=1) * scale
        names.update({str(int(i) + 1000 * k): n for i, n in objs.items()})
        d = _det_rows(det)
        d[0] += 100_000 * k
        d["side"] = d[[4, 5]].max(axis=1) * scale
        gts.append(gt)
        dets.append(d)
    gt, det = pd.concat(gts), pd.concat(dets)
    out: dict[str, dict[str, float]] = {}
    for lo, hi in SIZE_BINS:
        root = work / f"size_{lo}_{hi}"
        (root / "gt").mkdir(parents=True, exist_ok=True)
        g = gt.copy()
        g.loc[(g["side"] < lo) | (g["side"] >= hi), 8] = 0.0  # invisible: ignored in this bin
        g.drop(columns="side").to_csv(root / "gt" / "gt.txt", header=False, index=False)
        (root / "gt" / "objects.json").write_text(json.dumps(names))
        d = det[(det["side"] >= lo / 1.25) & (det["side"] < hi * 1.25)].copy()
        d["det"] = d.groupby(0).cumcount()
        d[list(range(10))].to_csv(root / "det.txt", header=False, index=False)
        d.rename(columns={0: "f"})[["f", "det", "label", "score"]].rename(
            columns={"f": "frame"}).to_csv(root / "det.labels.csv", index=False)
        ev = evaluate_detections(root / "det.txt", root / "gt")
        out[f"{lo}-{hi}"] = {c: round(ap, 4) for c, ap in ev.ap.items() if ev.n_gt.get(c)}
        out[f"{lo}-{hi}"]["n_gt"] = ev.n_gt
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


def measure(name: str, root: Path, model: Path, work: Path) -> dict:
    """AP50 per class, confusions and misses of ``model`` on one generated scene."""
    from subscene.detect import DetectOptions, run_detect
    from subscene.detect.ap import evaluate_detections

    det = work / f"{name}.det.txt"
    res = run_detect(root / "video.mp4", det, DetectOptions(backend="trained", model=model))
    ev = evaluate_detections(det, root / "gt")
    return {"ap50": {c: round(v, 4) for c, v in ev.ap.items() if v == v},
            "n_gt": {c: n for c, n in ev.n_gt.items() if n},
            "false_class": {f"{a}->{b}": n for (a, b), n in ev.confusions.items()},
            "missed": ev.missed, "fps": round(res.fps, 1)}


def _input_scale(root: Path) -> float:
    import cv2

    cap = cv2.VideoCapture(str(root / "video.mp4"))
    w, h = cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT)
    cap.release()
    return min(INPUT[0] / w, INPUT[1] / h)


def main() -> None:
    if sys.argv[1:2] == ["--compare"]:  # bench_detector.py --compare A.json B.json ...
        print(compare([Path(p) for p in sys.argv[2:]]))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True, help="train-detector output folder")
    ap.add_argument("--scenes", type=Path, default=Path("/tmp/bench_detector"))
    ap.add_argument("--frames", type=int, default=60, help="frames per single-object scene")
    ap.add_argument("--heldout", choices=("tuning", "test"),
                    help="the scenes of this half of bench/heldout_scenes.py, rendered small")
    ap.add_argument("--multi-frames", type=int, default=120, help="--heldout: frames per multi scene")
    ap.add_argument("--speed-frames", type=int, default=40)
    ap.add_argument("--threads", type=int, default=2, help="onnxruntime/torch threads")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--only", default="", help="comma-separated scene names (default all)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_detector.json"))
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    import torch

    torch.set_num_threads(args.threads)
    args.scenes.mkdir(parents=True, exist_ok=True)
    result: dict = {"model": str(args.model), "heldout": args.heldout, "scenes": {}}
    train_info = args.model / "train.json"
    if train_info.is_file():
        info = json.loads(train_info.read_text())
        result["training"] = {k: info.get(k) for k in ("steps", "seconds", "images_per_s",
                                                       "cpu_seconds_this_run", "final_loss")}
    only = {x for x in args.only.split(",") if x}
    scenes = (heldout(args.scenes, args.heldout, args.frames, args.multi_frames) if args.heldout
              else held_out(args.scenes, args.frames, only))
    work = args.out.with_suffix("")  # detections of this model, beside its report
    work.mkdir(parents=True, exist_ok=True)
    runs = []
    for name, root in scenes.items():
        if only and name not in only:
            continue
        result["scenes"][name] = measure(name, root, args.model, work)
        runs.append((work / f"{name}.det.txt", root / "gt", _input_scale(root)))
        logging.info("%s %s", name, result["scenes"][name])
    if args.heldout:
        result["by_size"] = pooled_by_size(runs, work)
    if not args.no_speed:
        result["speed"] = speed(args.model, args.scenes, args.speed_frames, args.threads)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(markdown(result))


def compare(paths: list[Path]) -> str:
    """Side by side: AP50 per scene and class, then per class and size, of several reports."""
    rs = [json.loads(p.read_text()) for p in paths]
    heads = [p.stem for p in paths]
    lines = ["| scene | class | gt boxes | " + " | ".join(f"AP50 {h}" for h in heads) + " |",
             "|---|---|---|" + "---|" * len(rs)]
    for name, r0 in rs[0]["scenes"].items():
        for c, n in r0["n_gt"].items():
            cells = [f"{r['scenes'].get(name, {}).get('ap50', {}).get(c, float('nan')):.3f}" for r in rs]
            lines.append(f"| {name} | {c} | {n} | " + " | ".join(cells) + " |")
    if all("by_size" in r for r in rs):
        bins = list(rs[0]["by_size"])
        lines += ["", "| class | " + " | ".join(f"{b} px: " + " / ".join(heads) for b in bins) + " |",
                  "|---|" + "---|" * len(bins)]
        for c in SUBJECTS:
            cells = [" / ".join(f"{r['by_size'][b][c]:.3f}" if c in r["by_size"][b] else "–"
                                for r in rs) + f" ({rs[0]['by_size'][b]['n_gt'].get(c, 0)})"
                     for b in bins]
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown(result: dict) -> str:
    lines = ["| scene | class | AP50 | gt boxes | wrong class | missed |", "|---|---|---|---|---|---|"]
    for name, r in result["scenes"].items():
        for c, ap in r["ap50"].items():
            if c not in r["n_gt"]:
                continue
            wrong = ", ".join(f"{k} {v}" for k, v in r["false_class"].items() if k.startswith(c + "->"))
            lines.append(f"| {name} | {c} | {ap:.3f} | {r['n_gt'][c]} | {wrong or 0} | "
                         f"{r['missed'].get(c, 0)} |")
    if "by_size" in result:
        lines += ["", "| class | " + " | ".join(f"AP50 {b} px" for b in result["by_size"]) + " |",
                  "|---|" + "---|" * len(result["by_size"])]
        for c in SUBJECTS:
            cells = [(f"{r[c]:.3f} ({r['n_gt'][c]})" if c in r else "–")
                     for r in result["by_size"].values()]
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
    if "speed" in result:
        lines += ["", "| backend | frame size | frames/s (loop) | frames/s (with model load) | "
                      "CPU ms/frame |", "|---|---|---|---|---|"]
        lines += [f"| {r['backend']} | {r['size']} | {r['fps_loop']} | {r['fps_with_load']} | "
                  f"{r['cpu_ms_per_frame']} |" for r in result["speed"]]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
