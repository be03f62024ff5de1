"""The paper's tracking experiment on generated videos: Deep SORT, Deep SORT + merge, peers.

    .venv/bin/python bench/bench_trackers.py --scene results/synth/multi
        [--detections results/multi/detections.txt | --model results/detector]
        [--work /tmp/bench_trackers] [--out /tmp/bench_trackers.json]

Detects the scene's video with the trained detector (``--model``) or reuses ``--detections``,
then tracks those same detections with Deep SORT at the workflow's defaults, merges (the
paper's correction, defaults) and, when the PyPI package ``trackers`` is importable, runs its
motion-only peers (ByteTrack, OC-SORT, SORT) on the same detections. Per tracker: the IDs of
each true object (paper Table 9), each object's best-ID coverage, IDF1, MOTA, ID switches and,
when ``subscene.tracking.metrics`` provides it, HOTA.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import pandas as pd


def peers(video: Path, detections: Path, work: Path) -> dict[str, Path]:
    """Tracks of the ``trackers`` package's peers on the same detections (MOT files)."""
    try:
        import numpy as np
        import supervision as sv  # noqa: F401  (the peers' detection container)
        import trackers
    except ImportError:
        logging.info("PyPI package 'trackers' not installed: peers skipped")
        return {}
    from subscene.core.mot import read_mot

    det = read_mot(detections)
    out = {}
    for name in ("ByteTrackTracker", "OCSORTTracker", "SORTTracker"):
        cls = getattr(trackers, name, None)
        if cls is None:
            continue
        tracker = cls()
        rows = []
        for frame in range(1, int(det["frame"].max()) + 1):
            g = det[det["frame"] == frame]
            xyxy = g[["left", "top", "width", "height"]].to_numpy(float).copy()
            xyxy[:, 2:] += xyxy[:, :2]
            dets = sv.Detections(xyxy=xyxy.reshape(-1, 4), confidence=g["conf"].to_numpy(float),
                                 class_id=np.zeros(len(g), int))
            res = tracker.update(dets)
            for box, tid in zip(res.xyxy, res.tracker_id, strict=True):
                if tid is None or tid < 0:
                    continue
                rows.append(f"{frame},{int(tid) + 1},{box[0]:.2f},{box[1]:.2f},{box[2] - box[0]:.2f},"
                            f"{box[3] - box[1]:.2f},1,-1,-1,-1")
        path = work / f"{name}.txt"
        path.write_text("".join(r + "\n" for r in rows))
        out[name.replace("Tracker", "")] = path
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", type=Path, required=True, help="generated scene folder (video.mp4, gt/)")
    ap.add_argument("--detections", type=Path, help="MOT detections to track (default: detect with --model)")
    ap.add_argument("--model", type=Path, help="train-detector folder (used without --detections)")
    ap.add_argument("--work", type=Path, default=Path("/tmp/bench_trackers"))
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_trackers.json"))
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    from subscene.core.groundtruth import object_names, read_gt_boxes
    from subscene.core.mot import read_mot
    from subscene.detect import DetectOptions, run_detect
    from subscene.tracking import metrics as tm
    from subscene.tracking.gantt import OTHER, id_table
    from subscene.tracking.merge import MergeOptions, merge_tracks
    from subscene.tracking.track import TrackOptions, run_track

    args.work.mkdir(parents=True, exist_ok=True)
    video, gt_dir = args.scene / "video.mp4", args.scene / "gt"
    det = args.detections
    if det is None:
        if args.model is None:
            ap.error("give --detections or --model")
        det = run_detect(video, args.work / "detections.txt",
                         DetectOptions(backend="trained", model=args.model)).detections
    tracks = run_track(video, det, args.work / "tracks.txt", TrackOptions()).tracks
    merged = merge_tracks(tracks, args.work / "merged.txt", MergeOptions(), args.work / "merges.csv")
    runs = {"DeepSORT": tracks, "DeepSORT+merge": merged.tracks, **peers(video, det, args.work)}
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


if __name__ == "__main__":
    main()
