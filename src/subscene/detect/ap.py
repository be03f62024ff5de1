"""Detection quality against the generator's ground truth: AP50 per class and class confusions.

AP is the area under the all-point interpolated precision/recall curve (PASCAL VOC 2010+) at
IoU 0.5, detections matched greedily in score order, one detection per ground-truth box. A
ground-truth box that is mostly hidden (``visibility < min_visibility``) or tiny (a side below
``min_side`` pixels, e.g. a sliver of an object leaving the picture) is *ignored*: finding it
is not required, and a detection on it is neither a hit nor a false alarm.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from subscene.core.errors import InputError
from subscene.core.geometry import pairwise_iou
from subscene.core.groundtruth import object_names, read_gt_boxes
from subscene.core.mot import labels_path, read_mot


@dataclass
class APResult:
    ap: dict[str, float]  # class -> AP50 (NaN: class not in the ground truth)
    n_gt: dict[str, int]
    n_det: dict[str, int]
    confusions: Counter = field(default_factory=Counter)  # (true class, detected class) -> n
    missed: dict[str, int] = field(default_factory=dict)  # gt boxes without any IoU>=0.5 box


def gt_classes(gt_dir: str | Path) -> dict[int, str]:
    """Ground-truth ID -> object name, from the generator's ``objects.json``."""
    names = object_names(gt_dir)
    if not names:
        raise InputError(f"{gt_dir}: no objects.json; AP needs the class of every ground-truth ID")
    return names


def read_detections(path: str | Path) -> pd.DataFrame:
    """MOT detections with their ``label`` from the labels sidecar."""
    path = Path(path)
    det = read_mot(path)
    side = labels_path(path)
    if not side.is_file():
        raise InputError(f"{side} not found: AP per class needs the detections' labels")
    lab = pd.read_csv(side)
    det = det.assign(det=det.groupby("frame").cumcount().to_numpy())
    return det.merge(lab[["frame", "det", "label"]], on=["frame", "det"], how="left")


def average_precision(hits: np.ndarray, scores: np.ndarray, n_gt: int) -> float:
    if n_gt == 0:
        return float("nan")
    if not len(scores):
        return 0.0
    order = np.argsort(-scores, kind="stable")
    tp = np.cumsum(hits[order])
    fp = np.cumsum(1 - hits[order])
    recall = tp / n_gt
    precision = tp / np.maximum(tp + fp, 1e-12)
    r = np.concatenate([[0.0], recall, [1.0]])
    p = np.concatenate([[1.0], precision, [0.0]])
    p = np.maximum.accumulate(p[::-1])[::-1]
    return float(np.sum((r[1:] - r[:-1]) * p[1:]))


def evaluate_detections(detections: str | Path, gt_dir: str | Path, iou: float = 0.5,
                        min_visibility: float = 0.25, min_side: float = 8.0) -> APResult:
    det = read_detections(detections)
    gt = read_gt_boxes(gt_dir)
    names = gt_classes(gt_dir)
    gt = gt.assign(label=[names.get(int(i), f"id{i}") for i in gt["id"]])
    gt = gt.assign(ignore=(gt["visibility"] < min_visibility)
                   | (gt["width"] < min_side) | (gt["height"] < min_side))
    classes = sorted(set(names.values()) | set(det["label"].dropna()))
    gt_by = {int(f): g for f, g in gt.groupby("frame")}
    det_by = {int(f): d for f, d in det.groupby("frame")}
    hits: dict[str, list[tuple[float, int]]] = {c: [] for c in classes}
    confusions: Counter = Counter()
    missed: Counter = Counter()
    for frame in sorted(set(gt_by) | set(det_by)):
        g = gt_by.get(frame)
        d = det_by.get(frame)
        gboxes = g[["left", "top", "width", "height"]].to_numpy(float) if g is not None else np.zeros((0, 4))
        dboxes = d[["left", "top", "width", "height"]].to_numpy(float) if d is not None else np.zeros((0, 4))
        ious = pairwise_iou(gboxes, dboxes) if len(gboxes) and len(dboxes) else np.zeros((len(gboxes), len(dboxes)))
        if g is not None:
            for i, r in enumerate(g.itertuples(index=False)):
                if r.ignore:
                    continue
                j = int(np.argmax(ious[i])) if len(dboxes) else -1
                if j < 0 or ious[i, j] < iou:
                    missed[r.label] += 1
                elif d.iloc[j]["label"] != r.label:
                    confusions[(r.label, str(d.iloc[j]["label"]))] += 1
        if d is None:
            continue
        for c in classes:
            dc = np.flatnonzero((d["label"] == c).to_numpy())
            gc = np.flatnonzero((g["label"] == c).to_numpy()) if g is not None else np.zeros(0, int)
            taken = set()
            for j in dc[np.argsort(-d["conf"].to_numpy()[dc], kind="stable")]:
                score = float(d.iloc[j]["conf"])
                best, best_iou = -1, iou
                for i in gc:
                    if i in taken:
                        continue
                    if ious[i, j] >= best_iou:
                        best, best_iou = i, ious[i, j]
                if best < 0:
                    # A box on an ignored object (any class) does not count at all.
                    if g is not None and any(ious[i, j] >= iou and bool(g.iloc[i]["ignore"])
                                             for i in range(len(g))):
                        continue
                    hits[c].append((score, 0))
                elif bool(g.iloc[best]["ignore"]):
                    taken.add(best)
                else:
                    taken.add(best)
                    hits[c].append((score, 1))
    n_gt = {c: int(((gt["label"] == c) & ~gt["ignore"]).sum()) for c in classes}
    ap = {}
    for c in classes:
        arr = np.array(hits[c], float).reshape(-1, 2)
        ap[c] = average_precision(arr[:, 1], arr[:, 0], n_gt[c])
    n_det = {c: int((det["label"] == c).sum()) for c in classes}
    return APResult(ap, n_gt, n_det, confusions, dict(missed))
