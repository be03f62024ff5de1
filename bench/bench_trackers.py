"""The paper's tracking experiment on generated videos: Deep SORT, Deep SORT + merge, peers.

One scene, with the IDs of each true object (paper Table 9), as JSON:

    .venv/bin/python bench/bench_trackers.py --scene results/synth/multi
        [--detections results/multi/detections.txt | --model results/detector]
        [--work /tmp/bench_trackers] [--out /tmp/bench_trackers.json]

Every generated video, side by side (issue 10 item 7), as CSV + Markdown:

    nice -n 10 .venv/bin/python bench/bench_trackers.py --sweep
        [--kinds multi,uncontrolled,controlled,orbit] [--objects truck,car,...]
        [--backends motion[,trained] --model results/detector] [--scene-seed N]
        [--work /tmp/bench_trackers] [--out /tmp/bench_trackers.csv]

One scene: detects the scene's video with the trained detector (``--model``) or reuses
``--detections``, then tracks those same detections with Deep SORT at the workflow's
defaults, merges (the paper's correction, defaults) and runs the motion-only peers of the
PyPI package ``trackers`` (ByteTrack, OC-SORT, SORT) on the same detections. Per tracker: the
IDs of each true object (paper Table 9), each object's best-ID coverage, IDF1, MOTA, ID
switches and HOTA.

Sweep: renders every kind (small sizes: multi 480x270/180 frames, the others 320x240/120
frames) with ``subscene.synth``, detects each video once per backend and runs the same
trackers on those detections; one CSV row per video, detector and tracker (HOTA, DetA, AssA,
IDF1, MOTA, IDs, ID switches, seconds) and a Markdown table beside it (``.md``) that ends with
the issue's check, Deep SORT + merge against the best peer's HOTA. Scenes, detections and
Deep SORT tracks are kept under ``--work`` and re-used when present (delete it to recompute).

The peers run at their defaults with the video's frame rate (their lost-track buffer, 30
frames at 30 fps, equals Deep SORT's ``max_age``), on every frame of the video, twice: with
the detector's scores, and with every score 1 ("scores=1"). The second run is there because
ByteTrack and OC-SORT split detections at a confidence of 0.6 and start tracks only above
it, while the ``motion`` backend's score is a blob's fill fraction, not a confidence; Deep
SORT ignores scores. The best peer is the best of both runs. Metrics are
:func:`subscene.tracking.metrics.compute_metrics` (HOTA as TrackEval defines it).

Merge modes on the held-out scenes (issue 25), one row per scene and merge variant and a
summary per variant (CSV + Markdown):

    nice -n 10 .venv/bin/python bench/bench_trackers.py --heldout tuning
        [--backends trained --model results/detector] [--size 480x270 --frames 180]
        [--merge-variant handoff --merge-variant predict:iou=0.4,history=5 ...]

renders the multi scenes of one half of ``bench/heldout_scenes.py``, detects and tracks each
once (Deep SORT at its defaults, which writes the appearance sidecar), then merges the same
tracks with every variant (default: each of ``subscene.tracking.merge.MODES`` at its
defaults; a variant is ``MODE[:field=value,...]`` of ``MergeOptions`` fields). Per row: IDs
after merge on true objects and other IDs, each object's best-ID coverage (mean and lowest),
HOTA, and the joins that crossed two true objects (per merged ID, the number of true objects
its tracks followed before merging, less one). ``--merge-mode`` sets the mode of "DeepSORT+merge" in the other runs.

``trackers`` is not a project dependency: ``pip install --no-deps -r bench/requirements.txt``
(its own requirements would add opencv-python beside opencv-python-headless).
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import logging
import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

PEERS = {"ByteTrack": "ByteTrackTracker", "OCSORT": "OCSORTTracker", "SORT": "SORTTracker"}
INSTALL = ("peer trackers skipped: they need the PyPI package 'trackers' (not a project "
           "dependency). Install it without its own requirements, which would add opencv-python "
           "beside opencv-python-headless and break the COCO detector:\n"
           "    .venv/bin/pip install --no-deps -r bench/requirements.txt")
KINDS = ["multi", "uncontrolled", "controlled", "orbit"]
OBJECTS = ["truck", "car", "airplane", "banana", "broccoli"]
SMALL = {"multi": ((480, 270), 180)}  # every other kind: 320x240, 120 frames
FIELDS = ["video", "kind", "object", "detector", "tracker", "gt_objects", "num_ids", "hota",
          "deta", "assa", "idf1", "mota", "num_switches", "seconds"]


@functools.cache
def peer_classes() -> dict[str, type]:
    """The ``trackers`` peers by name; {} (and the install line logged once) when it is absent."""
    try:
        import supervision  # noqa: F401  (the peers' detection container)
        import trackers
    except ImportError as exc:
        logging.warning("%s (%s)", INSTALL, exc)
        return {}
    found = {name: getattr(trackers, cls) for name, cls in PEERS.items() if hasattr(trackers, cls)}
    if len(found) < len(PEERS):
        logging.warning("trackers has no %s (this bench is written for trackers 2.6)",
                        ", ".join(sorted(set(PEERS) - set(found))))
    return found


def run_peer(cls: type, video: Path, detections: Path, out: Path, unit_scores: bool) -> Path:
    """Track MOT ``detections`` with one ``trackers`` tracker at its defaults; write MOT ``out``.

    Stepped on every frame of the video, empty ones included, so a miss ages its tracks as in
    Deep SORT. Boxes it leaves unassigned (``tracker_id`` -1: not yet confirmed, or unmatched)
    are not written, as the tracker means them to be dropped. IDs are 1-based as in MOT files.
    """
    import supervision as sv

    from subscene.core.atomic import atomic_path
    from subscene.core.mot import read_mot
    from subscene.core.video import probe

    info = probe(video)
    det = read_mot(detections)
    by_frame = {int(f): g for f, g in det.groupby("frame")}
    tracker = cls(frame_rate=float(info.fps))
    rows = []
    for frame in range(1, info.n_frames + 1):
        g = by_frame.get(frame)
        ltwh = np.empty((0, 4)) if g is None else g[["left", "top", "width", "height"]].to_numpy(float)
        conf = np.ones(len(ltwh)) if unit_scores or g is None else g["conf"].to_numpy(float)
        res = tracker.update(sv.Detections(
            xyxy=np.column_stack([ltwh[:, :2], ltwh[:, :2] + ltwh[:, 2:]]).astype(np.float32),
            confidence=conf.astype(np.float32), class_id=np.zeros(len(ltwh), dtype=int)))
        for box, tid, score in zip(res.xyxy, res.tracker_id, res.confidence, strict=True):
            if tid is None or tid < 0:
                continue
            rows.append(f"{frame},{int(tid) + 1},{box[0]:.2f},{box[1]:.2f},{box[2] - box[0]:.2f},"
                        f"{box[3] - box[1]:.2f},{float(score):.4f},-1,-1,-1\n")
    with atomic_path(out) as tmp:
        tmp.write_text("".join(rows))
    return out


def peers(video: Path, detections: Path, work: Path) -> dict[str, tuple[Path, float]]:
    """Tracks (and seconds) of the ``trackers`` peers on the same detections, both score runs."""
    out = {}
    for name, cls in peer_classes().items():
        for unit in (False, True):
            label = name + (" (scores=1)" if unit else "")
            t0 = time.perf_counter()
            path = run_peer(cls, video, detections,
                            work / f"{name}{'-scores1' if unit else ''}.txt", unit)
            out[label] = (path, time.perf_counter() - t0)
    return out


def deep_sort(video: Path, det: Path, work: Path, reuse: bool = False, *,
              merge_mode: str = "handoff") -> tuple[dict[str, tuple[Path, float]], object]:
    """Deep SORT and Deep SORT + merge at the workflow's defaults: {name: (tracks, seconds)}.

    ``reuse`` keeps tracks already in ``work`` (seconds NaN then); returns the merge result
    too. ``merge_mode`` is the merge's mode (the other merge options at their defaults).
    """
    from subscene.tracking.merge import MergeOptions, merge_tracks
    from subscene.tracking.track import TrackOptions, run_track

    tracks, seconds = work / "tracks.txt", math.nan
    if not (reuse and tracks.is_file()):
        t0 = time.perf_counter()
        tracks = run_track(video, det, tracks, TrackOptions()).tracks
        seconds = time.perf_counter() - t0
    t0 = time.perf_counter()
    merged = merge_tracks(tracks, work / "merged.txt", MergeOptions(mode=merge_mode),
                          work / "merges.csv")
    return ({"DeepSORT": (tracks, seconds),
             "DeepSORT+merge": (merged.tracks, time.perf_counter() - t0)}, merged)


def one_scene(args: argparse.Namespace, ap: argparse.ArgumentParser) -> None:
    """The Table 9 run of one scene (JSON)."""
    from subscene.core.groundtruth import object_names, read_gt_boxes
    from subscene.core.mot import read_mot
    from subscene.detect import DetectOptions, run_detect
    from subscene.tracking import metrics as tm
    from subscene.tracking.gantt import OTHER, id_table

    args.work.mkdir(parents=True, exist_ok=True)
    video, gt_dir = args.scene / "video.mp4", args.scene / "gt"
    det = args.detections
    if det is None:
        if args.model is None:
            ap.error("give --detections or --model")
        det = run_detect(video, args.work / "detections.txt",
                         DetectOptions(backend="trained", model=args.model)).detections
    ours, merged = deep_sort(video, det, args.work, merge_mode=args.merge_mode)
    tracks = ours["DeepSORT"][0]
    runs = {name: path for name, (path, _) in {**ours, **peers(video, det, args.work)}.items()}
    gt = read_gt_boxes(gt_dir)
    names = object_names(gt_dir)
    before = read_mot(tracks)
    result = {"scene": str(args.scene), "detections": str(det), "n_merges": merged.n_merges,
              "trackers": {}}
    for name, path in runs.items():
        m = tm.compute_metrics(gt_dir / "gt.txt", path)
        table = id_table(before if name == "DeepSORT+merge" else read_mot(path), read_mot(path), gt, names)
        objects = {r.object: {"ids": r.ids_after, "n_ids": int(r.n_ids_after),
                              "best_id_coverage": round(float(r.best_id_coverage), 3)}
                   for r in table.itertuples(index=False) if r.object != OTHER}
        other = table.loc[table["object"] == OTHER].iloc[0]
        result["trackers"][name] = {
            "ids": int(read_mot(path)["id"].nunique()), "objects": objects,
            "other_ids": other.ids_after, **{k: round(float(m[k]), 4) for k in
                                             ("idf1", "mota", "num_switches") if k in m},
            **({"hota": round(float(m["hota"]), 4)} if "hota" in m else {})}
        logging.info("%s %s", name, result["trackers"][name])
    if merged.log is not None and merged.log.is_file():
        result["merges"] = pd.read_csv(merged.log).to_dict("records")
    args.out.write_text(json.dumps(result, indent=1, default=str) + "\n")
    print(json.dumps(result, indent=1, default=str))


def sweep_scenes(args: argparse.Namespace):
    """(name, kind, object, scene folder) of every video, each rendered when first needed."""
    from subscene.synth.generate import SynthOptions, generate

    for kind in args.kinds:
        objs = [tuple(args.objects[:2]) if len(args.objects) >= 2 else ("truck", "car")] \
            if kind == "multi" else [(o,) for o in args.objects]
        for obj in objs:
            (w, h), n = SMALL.get(kind, ((320, 240), 120))
            if args.size:
                w, h = (int(v) for v in args.size.lower().split("x"))
            n = args.frames or n
            name = f"{kind}-{'+'.join(obj)}"
            seed = "" if args.scene_seed is None else f"_s{args.scene_seed}"
            folder = args.work / f"{name}_{w}x{h}_{n}f{seed}"
            if not (folder / "video.mp4").is_file():
                generate(kind, folder, SynthOptions(objects=obj, scene_seed=args.scene_seed,
                                                    frames=n, width=w, height=h))
            yield name, kind, ",".join(obj), folder


def sweep(args: argparse.Namespace, ap: argparse.ArgumentParser) -> None:
    """Every generated video and backend: CSV + Markdown."""
    from subscene.core.mot import read_mot
    from subscene.detect import DetectOptions, run_detect
    from subscene.tracking.metrics import compute_metrics

    if "trained" in args.backends and args.model is None:
        ap.error("--backends trained needs --model (a subscene train-detector folder)")
    rows: list[dict] = []
    for name, kind, obj, folder in sweep_scenes(args):
        video, gt = folder / "video.mp4", folder / "gt"
        n_gt = int(read_mot(gt / "gt.txt")["id"].nunique())
        for backend in args.backends:
            work = folder / backend
            det = work / "detections.txt"
            if not det.is_file():
                model = {"model": args.model} if backend == "trained" else {}
                run_detect(video, det, DetectOptions(backend=backend, **model))
            ours, _ = deep_sort(video, det, work, reuse=True, merge_mode=args.merge_mode)
            for tracker, (path, seconds) in {**ours, **peers(video, det, work)}.items():
                m = compute_metrics(gt, path)
                row = {"video": name, "kind": kind, "object": obj, "detector": backend,
                       "tracker": tracker, "gt_objects": n_gt, "seconds": round(seconds, 2),
                       **{k: m[k] for k in FIELDS if k in m}}
                rows.append(row)
                logging.info("%-24s %-8s %-22s HOTA %.3f IDF1 %.3f IDs %d/%d", name, backend,
                             tracker, m["hota"], m["idf1"], m["num_ids"], n_gt)
    write_tables(args.out, FIELDS, rows, sweep_markdown(rows))


def write_tables(out: Path, fields: list[str], rows: list[dict], markdown: str) -> None:
    """``rows`` as CSV at ``out`` and ``markdown`` beside it (``.md``); both printed about."""
    from subscene.core.atomic import atomic_path

    with atomic_path(out) as tmp, tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in r.items()}
                    for r in rows)
    md = out.with_suffix(".md")
    with atomic_path(md) as tmp:
        tmp.write_text(markdown)
    print(md.read_text())
    print(f"wrote {out} and {md}")


def sweep_markdown(rows: list[dict]) -> str:
    def pct(v: float) -> str:
        return "–" if not math.isfinite(v) else f"{100 * v:.1f}"

    lines = ["| Video | Detector | Tracker | HOTA | DetA | AssA | IDF1 | MOTA | IDs (objects) | ID sw. |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['video']} | {r['detector']} | {r['tracker']} | {pct(r['hota'])} | "
                     f"{pct(r['deta'])} | {pct(r['assa'])} | {pct(r['idf1'])} | "
                     f"{pct(r['mota'])} | {int(r['num_ids'])} ({r['gt_objects']}) | "
                     f"{int(r['num_switches'])} |")
    lines += ["", "Ratios in %. One set of detections per video and detector, shared by every "
              "tracker; peers (PyPI trackers) at their defaults, 'scores=1' with every detection "
              "score set to 1.", "",
              "| Video | Detector | DeepSORT+merge HOTA | best peer | its HOTA | difference "
              "(points) | ≥ |", "|---|---|---|---|---|---|---|"]
    for key in dict.fromkeys((r["video"], r["detector"]) for r in rows):
        group = [r for r in rows if (r["video"], r["detector"]) == key]
        ours = next(r for r in group if r["tracker"] == "DeepSORT+merge")
        others = [r for r in group if not r["tracker"].startswith("DeepSORT")]
        if not others:
            continue
        best = max(others, key=lambda r: r["hota"])
        diff = ours["hota"] - best["hota"]
        lines.append(f"| {key[0]} | {key[1]} | {pct(ours['hota'])} | {best['tracker']} | "
                     f"{pct(best['hota'])} | {100 * diff:+.2f} | {'yes' if diff >= 0 else 'no'} |")
    return "\n".join(lines) + "\n"


HELDOUT_FIELDS = ["half", "scene", "detector", "variant", "gt_objects", "object_ids",
                  "other_ids", "n_merges", "mean_coverage", "min_coverage", "hota", "crossed"]


def merge_variant(text: str) -> tuple[str, object]:
    """``predict`` or ``predict:iou=0.4,gaps=0,1,2,5,10`` -> (the text, its MergeOptions)."""
    import dataclasses
    import re
    import typing

    from subscene.core.options import coerce
    from subscene.tracking.merge import MergeOptions

    mode, _, rest = text.partition(":")
    hints = typing.get_type_hints(MergeOptions)
    values: dict[str, object] = {"mode": mode.strip()}
    for item in filter(None, re.split(r",(?=\s*\w+=)", rest)):
        key, _, raw = item.partition("=")
        key = key.strip()
        if key not in {f.name for f in dataclasses.fields(MergeOptions)}:
            raise SystemExit(f"--merge-variant {text}: {key!r} is not a MergeOptions field")
        values[key] = coerce(hints[key], raw.strip(), key)
    return text, MergeOptions(**values)


def crossed_joins(before: pd.DataFrame, log: pd.DataFrame, gt: pd.DataFrame) -> int:
    """Joins that put two true objects under one ID: per merged ID, the true objects its
    tracks followed before merging (each track's mostly overlapped object), less one."""
    from subscene.tracking.gantt import assign_ids

    owner = assign_ids(before, gt)
    final = dict(zip(log["old_id"].astype(int), log["new_id"].astype(int), strict=True))
    objects: dict[int, set[int]] = {}
    for track, obj in owner.items():
        if obj is not None:
            objects.setdefault(final.get(int(track), int(track)), set()).add(obj)
    return sum(len(objs) - 1 for objs in objects.values())


def merge_rows(tracks: Path, gt_dir: Path, variants: list[tuple[str, object]], work: Path
               ) -> list[dict]:
    """Merge one tracks file with every variant; one row of HELDOUT_FIELDS (less the scene's
    own columns) per variant, the unmerged tracks first as "DeepSORT"."""
    from subscene.core.groundtruth import read_gt_boxes
    from subscene.core.mot import read_mot
    from subscene.tracking.gantt import OTHER, id_table
    from subscene.tracking.merge import merge_tracks
    from subscene.tracking.metrics import compute_metrics

    gt, before = read_gt_boxes(gt_dir), read_mot(tracks)
    runs: list[tuple[str, Path, pd.DataFrame]] = [("DeepSORT", tracks, pd.DataFrame(
        {"old_id": [], "new_id": []}))]
    for k, (name, options) in enumerate(variants):
        res = merge_tracks(tracks, work / f"merged-{k}.txt", options, work / f"merges-{k}.csv")
        runs.append((name, res.tracks, pd.read_csv(res.log)))
    rows = []
    for name, path, log in runs:
        table = id_table(before, read_mot(path), gt)
        objects = table.loc[table["object"] != OTHER]
        cover = objects["best_id_coverage"].astype(float)
        rows.append({"variant": name, "gt_objects": len(objects),
                     "object_ids": int(objects["n_ids_after"].sum()),
                     "other_ids": int(table.loc[table["object"] == OTHER, "n_ids_after"].iloc[0]),
                     "n_merges": len(log), "mean_coverage": float(cover.mean()),
                     "min_coverage": float(cover.min()),
                     "hota": float(compute_metrics(gt_dir, path)["hota"]),
                     "crossed": crossed_joins(before, log, gt)})
    return rows


def heldout_folder(scene, work: Path, size: tuple[int, int], frames: int) -> Path:
    """Render one ``heldout_scenes.Scene`` (multi) small, once."""
    from subscene.synth.generate import SynthOptions, generate

    folder = work / f"{scene.name}_{size[0]}x{size[1]}_{frames}f"
    if not (folder / "video.mp4").is_file():
        o = scene.options
        generate(scene.kind, folder, SynthOptions(
            objects=scene.objects, seed=scene.texture_seed, scene_seed=scene.scene_seed,
            frames=frames, width=size[0], height=size[1], elevation_deg=o.get("elevation"),
            **{k: o[k] for k in ("fill", "revolutions") if k in o}))
    return folder


def heldout(args: argparse.Namespace, ap: argparse.ArgumentParser) -> None:
    """Every merge variant on the multi scenes of one held-out half: CSV + Markdown."""
    import sys

    from subscene.detect import DetectOptions, run_detect
    from subscene.tracking.merge import MODES
    from subscene.tracking.track import TrackOptions, run_track

    sys.path.insert(0, str(Path(__file__).parent))
    from heldout_scenes import scenes

    if "trained" in args.backends and args.model is None:
        ap.error("--backends trained needs --model (a subscene train-detector folder)")
    variants = [merge_variant(v) for v in (args.merge_variant or MODES)]
    size = tuple(int(v) for v in (args.size or "480x270").lower().split("x"))
    rows: list[dict] = []
    for scene in scenes(args.heldout, kinds=("multi",)):
        folder = heldout_folder(scene, args.work, size, args.frames or 180)
        for backend in args.backends:
            work = folder / backend
            det, tracks = work / "detections.txt", work / "tracks.txt"
            if not det.is_file():
                model = {"model": args.model} if backend == "trained" else {}
                run_detect(folder / "video.mp4", det, DetectOptions(backend=backend, **model))
            if not tracks.is_file():
                run_track(folder / "video.mp4", det, tracks, TrackOptions())
            for row in merge_rows(tracks, folder / "gt", variants, work):
                rows.append({"half": args.heldout, "scene": scene.name, "detector": backend,
                             **row})
                logging.info("%s %s %s", scene.name, backend, row)
    write_tables(args.out, HELDOUT_FIELDS, rows, heldout_markdown(rows))


def heldout_markdown(rows: list[dict]) -> str:
    """Per variant (and detector) over the half's scenes, then one line per scene."""
    df = pd.DataFrame(rows)
    lines = ["| Detector | Merge | Scenes | IDs on objects (objects) | Other IDs | Merges | "
             "Best-ID coverage, mean (lowest) | HOTA, mean | Joins across two objects |",
             "|---|---|---|---|---|---|---|---|---|"]
    for (det, variant), g in df.groupby(["detector", "variant"], sort=False):
        lines.append(f"| {det} | {variant} | {len(g)} | {g['object_ids'].sum()} "
                     f"({g['gt_objects'].sum()}) | {g['other_ids'].sum()} | "
                     f"{g['n_merges'].sum()} | {100 * g['mean_coverage'].mean():.1f} "
                     f"({100 * g['min_coverage'].min():.1f}) | {100 * g['hota'].mean():.1f} | "
                     f"{g['crossed'].sum()} |")
    lines += ["", "| Scene | Detector | Merge | IDs on objects (objects) | Other IDs | Merges | "
              "Coverage mean (lowest) | HOTA | Crossed |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['detector']} | {r['variant']} | {r['object_ids']} "
                     f"({r['gt_objects']}) | {r['other_ids']} | {r['n_merges']} | "
                     f"{100 * r['mean_coverage']:.1f} ({100 * r['min_coverage']:.1f}) | "
                     f"{100 * r['hota']:.1f} | {r['crossed']} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    names = lambda s: [x.strip() for x in s.split(",") if x.strip()]  # noqa: E731
    ap.add_argument("--scene", type=Path, help="one generated scene folder (video.mp4, gt/)")
    ap.add_argument("--detections", type=Path, help="MOT detections to track (default: detect with --model)")
    ap.add_argument("--model", type=Path, help="train-detector folder (used without --detections)")
    ap.add_argument("--sweep", action="store_true", help="every generated video instead of --scene")
    ap.add_argument("--kinds", type=names, default=KINDS, help=f"sweep: kinds (default {','.join(KINDS)})")
    ap.add_argument("--objects", type=names, default=OBJECTS,
                    help="sweep: objects of the single-object kinds; multi takes the first two "
                         "(default all five, multi truck,car)")
    ap.add_argument("--backends", type=names, default=["motion"],
                    help="sweep: detection backends, e.g. motion,trained (default motion)")
    ap.add_argument("--size", help="sweep: WIDTHxHEIGHT of every kind (default multi 480x270, others 320x240)")
    ap.add_argument("--frames", type=int, help="sweep: frames of every kind (default multi 180, others 120)")
    ap.add_argument("--scene-seed", type=int, help="sweep: synth scene seed (default: the demo layout)")
    ap.add_argument("--heldout", choices=("tuning", "test"),
                    help="every merge variant on the multi scenes of this held-out half")
    ap.add_argument("--merge-mode", default="handoff",
                    help="--scene/--sweep: mode of DeepSORT+merge (default handoff)")
    ap.add_argument("--merge-variant", action="append",
                    help="--heldout: MODE[:field=value,...] of MergeOptions, repeatable "
                         "(default: every mode at its defaults)")
    ap.add_argument("--work", type=Path, default=Path("/tmp/bench_trackers"))
    ap.add_argument("--out", type=Path, help="JSON (--scene) or CSV (--sweep, Markdown beside it); "
                                             "default /tmp/bench_trackers.json or .csv")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    if sum((args.sweep, args.scene is not None, args.heldout is not None)) != 1:
        ap.error("give --scene (one scene, Table 9), --sweep (every generated video) or "
                 "--heldout HALF (merge modes on held-out scenes)")
    bad = [k for k in args.kinds if k not in KINDS]
    if bad:
        ap.error(f"--kinds: unknown {', '.join(bad)} (choose from {', '.join(KINDS)})")
    args.out = args.out or Path(f"/tmp/bench_trackers.{'json' if args.scene else 'csv'}")
    (sweep if args.sweep else heldout if args.heldout else one_scene)(args, ap)


if __name__ == "__main__":
    main()
