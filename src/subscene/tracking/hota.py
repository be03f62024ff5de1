"""HOTA (Luiten et al., IJCV 2021) as TrackEval computes it, for one sequence of boxes.

Higher Order Tracking Accuracy splits tracking into detection and association and scores both
at 19 localisation thresholds ``alpha = 0.05, 0.10, ..., 0.95``:

1. Global alignment. For every gt ID ``g`` and track ID ``k``, each frame adds the pair's IoU
   normalised by the two boxes' IoUs with everything else in that frame; divided by
   ``frames(g) + frames(k) - that sum`` this is how much ``g`` and ``k`` are one identity
   over the whole video.
2. Per frame, boxes are paired by the Hungarian algorithm on ``alignment * IoU`` (so an ID that
   has followed an object keeps it); at each ``alpha`` a pair with IoU >= alpha is a true
   positive (TP), unpaired gt boxes are misses (FN), unpaired track boxes false positives (FP).
3. ``DetA = TP / (TP + FN + FP)``; ``AssA`` = mean over the TPs of the association Jaccard
   ``TPA / (TPA + FNA + FPA)`` of the pair's two IDs (frames they share as a TP over the frames
   either has); ``HOTA = sqrt(DetA * AssA)``; ``LocA`` = mean IoU of the TPs.

The reported HOTA, DetA, AssA, LocA (and the recall/precision parts) are means over the 19
thresholds, as TrackEval's summaries print them. Boxes of gt rows with flag 0 are not given
to this module (the reader drops them), as TrackEval's MOTChallenge loader does.

Written from the paper and checked against TrackEval 1.3 (``tests/test_metrics.py``); it needs
neither TrackEval nor its OpenCV 5 dependency.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

from subscene.core.geometry import pairwise_iou

ALPHAS = np.arange(0.05, 0.99, 0.05)
"""The localisation thresholds (19 values, TrackEval's)."""
HOTA_FIELDS = ("hota", "deta", "assa", "loca", "detre", "detpr", "assre", "asspr")
_EPS = np.finfo(float).eps

Frame = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(gt IDs, track IDs, IoU matrix gt x track) of one frame."""


def frames_of(gt: pd.DataFrame, tracks: pd.DataFrame) -> list[Frame]:
    """Per frame present in either table: gt IDs, track IDs and their box IoUs."""
    box = ["left", "top", "width", "height"]
    by_gt = {int(f): g for f, g in gt.groupby("frame")}
    by_tr = {int(f): t for f, t in tracks.groupby("frame")}
    empty = gt.iloc[:0]
    out = []
    for frame in sorted(set(by_gt) | set(by_tr)):
        g, t = by_gt.get(frame, empty), by_tr.get(frame, empty)
        out.append((g["id"].to_numpy(np.int64), t["id"].to_numpy(np.int64),
                    pairwise_iou(g[box].to_numpy(float), t[box].to_numpy(float))))
    return out


def _dense(ids: Iterable[np.ndarray]) -> dict[int, int]:
    values = sorted({int(i) for a in ids for i in a})
    return {v: k for k, v in enumerate(values)}


def hota_arrays(frames: Sequence[Frame]) -> dict[str, np.ndarray]:
    """HOTA and its parts at every threshold of :data:`ALPHAS` (arrays of 19 values)."""
    n_alpha = len(ALPHAS)
    tp, fn, fp = (np.zeros(n_alpha) for _ in range(3))
    loc_sum = np.zeros(n_alpha)
    n_gt = sum(len(g) for g, _, _ in frames)
    n_tr = sum(len(t) for _, t, _ in frames)
    if n_gt == 0 or n_tr == 0:
        # nothing to pair: all misses or all false positives, localisation undefined (1)
        fn[:], fp[:] = n_gt, n_tr
        zeros = np.zeros(n_alpha)
        return _finish(tp, fn, fp, np.ones(n_alpha), zeros, zeros, zeros)

    gt_index = _dense(g for g, _, _ in frames)
    tr_index = _dense(t for _, t, _ in frames)
    dense = [(np.array([gt_index[int(i)] for i in g], dtype=np.int64),
              np.array([tr_index[int(i)] for i in t], dtype=np.int64), iou)
             for g, t, iou in frames]

    # 1. global alignment between every gt ID and track ID
    overlap = np.zeros((len(gt_index), len(tr_index)))
    gt_frames = np.zeros((len(gt_index), 1))
    tr_frames = np.zeros((1, len(tr_index)))
    for g, t, iou in dense:
        others = iou.sum(0)[None, :] + iou.sum(1)[:, None] - iou
        share = np.zeros_like(iou)
        ok = others > _EPS
        share[ok] = iou[ok] / others[ok]
        overlap[g[:, None], t[None, :]] += share
        gt_frames[g] += 1
        tr_frames[0, t] += 1
    alignment = overlap / (gt_frames + tr_frames - overlap)

    # 2. per-frame pairing, counted at every threshold
    pair_frames = np.zeros((n_alpha, len(gt_index), len(tr_index)))
    for g, t, iou in dense:
        if len(g) == 0 or len(t) == 0:
            fn += len(g)
            fp += len(t)
            continue
        rows, cols = linear_sum_assignment(-(alignment[g[:, None], t[None, :]] * iou))
        paired = iou[rows, cols]
        for a, alpha in enumerate(ALPHAS):
            hit = paired >= alpha - _EPS
            n_hit = int(hit.sum())
            tp[a] += n_hit
            fn[a] += len(g) - n_hit
            fp[a] += len(t) - n_hit
            if n_hit:
                loc_sum[a] += paired[hit].sum()
                pair_frames[a, g[rows[hit]], t[cols[hit]]] += 1

    # 3. association of each pair of IDs, weighted by its true positives
    assa, assre, asspr = (np.zeros(n_alpha) for _ in range(3))
    for a in range(n_alpha):
        tpa = pair_frames[a]
        per_tp = np.maximum(1, tp[a])
        assa[a] = np.sum(tpa * tpa / np.maximum(1, gt_frames + tr_frames - tpa)) / per_tp
        assre[a] = np.sum(tpa * tpa / np.maximum(1, gt_frames)) / per_tp
        asspr[a] = np.sum(tpa * tpa / np.maximum(1, tr_frames)) / per_tp
    loca = np.maximum(1e-10, loc_sum) / np.maximum(1e-10, tp)
    return _finish(tp, fn, fp, loca, assa, assre, asspr)


def _finish(tp: np.ndarray, fn: np.ndarray, fp: np.ndarray, loca: np.ndarray,
            assa: np.ndarray, assre: np.ndarray, asspr: np.ndarray) -> dict[str, np.ndarray]:
    deta = tp / np.maximum(1, tp + fn + fp)
    return {"hota": np.sqrt(deta * assa), "deta": deta, "assa": assa, "loca": loca,
            "detre": tp / np.maximum(1, tp + fn), "detpr": tp / np.maximum(1, tp + fp),
            "assre": assre, "asspr": asspr, "tp": tp, "fn": fn, "fp": fp}


def hota(gt: pd.DataFrame, tracks: pd.DataFrame) -> dict[str, float]:
    """HOTA, DetA, AssA, LocA, DetRe, DetPr, AssRe, AssPr (means over the 19 thresholds)."""
    arrays = hota_arrays(frames_of(gt, tracks))
    return {k: float(np.mean(arrays[k])) for k in HOTA_FIELDS}
