"""``subscene merge --mode predict``'s score: where an ended track would be after a gap.

A track ``A`` ends at frame ``t`` and a track ``B`` starts at ``s > t``. ``A``'s box is carried
from ``t`` to ``s`` at the constant velocity of its centre and size fitted over its last few
boxes (OC-SORT's observation-centric recovery carries an object the same way, from its
observations rather than from a coasting filter), and compared with ``B``'s first box; so is
each of those last boxes (an object that stopped, or turned back, is found where it was). The
score is the best of these IoUs.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from subscene.core.geometry import box_iou


def carried_box(boxes: np.ndarray, frames: np.ndarray, frame: int) -> np.ndarray:
    """The last of ``boxes`` (left, top, width, height at ``frames``, oldest first) carried
    to ``frame`` at the constant velocity of centre and size fitted (least squares) over all."""
    state = np.column_stack([boxes[:, :2] + boxes[:, 2:] / 2, boxes[:, 2:]])  # cx, cy, w, h
    t = np.asarray(frames, dtype=float)
    velocity = np.zeros(4)
    if len(t) > 1:
        dt = t - t.mean()
        velocity = dt @ (state - state.mean(axis=0)) / float(dt @ dt)
    cx, cy, w, h = state[-1] + velocity * (frame - t[-1])
    # a size rate carried over a long gap shrinks boxes to nothing or blows them up
    w, h = np.clip([w, h], state[-1, 2:] / 2, state[-1, 2:] * 2)
    return np.array([cx - w / 2, cy - h / 2, w, h])


def predicted_ious(boxes: np.ndarray, frames: np.ndarray, rows_a: np.ndarray,
                   rows_b: np.ndarray, history: Callable[[int], list[int]]) -> np.ndarray:
    """Score of each pair of input rows (``A``'s last box, ``B``'s first box).

    ``boxes`` and ``frames`` are per input row; ``history(row)`` gives the rows of ``A``'s last
    boxes up to ``row``, oldest first. A pair inside one frame (a handoff with overlap) keeps
    the IoU of its two boxes.
    """
    scores = box_iou(boxes[rows_a], boxes[rows_b])
    across = np.flatnonzero(frames[rows_b] > frames[rows_a])
    if not len(across):
        return scores
    hist = {ra: history(ra) for ra in set(rows_a[across].tolist())}
    carried = np.array([carried_box(boxes[hist[int(rows_a[i])]], frames[hist[int(rows_a[i])]],
                                    int(frames[rows_b[i]])) for i in across])
    np.maximum.at(scores, across, box_iou(carried, boxes[rows_b[across]]))
    pairs = [(i, h) for i in across.tolist() for h in hist[int(rows_a[i])]]
    events, past = (np.array(v, dtype=np.int64) for v in zip(*pairs, strict=True))
    np.maximum.at(scores, events, box_iou(boxes[past], boxes[rows_b[events]]))
    return scores
