"""``subscene merge --mode predict``'s last pass: joins on appearance across long absences.

An object that leaves the view, or stands behind a panel, for longer than the largest gap of
``merge.gaps`` comes back under a new ID whose first box lies nowhere near where the old one
ended, so no overlap score can join them. Offline trackers re-identify such tracklets by
appearance (StrongSORT's appearance-free link is the box-only counterpart). Here an ID ``A``
that ends and an ID ``B`` that starts at most ``reid_gap`` frames later are one object when

* they never share a frame (so the join can never put one ID on two objects seen at once),
* the detector gave both the same class, and
* the cosine distance from ``A``'s last to ``B``'s first mean embedding (Deep SORT's, from
  the tracks' ``.embeddings.npz`` sidecar) is at most ``reid_distance``.

Pairs are joined closest first, and each join is re-checked against the merged state, so
a chain of absences (A, then B, then C) becomes one ID. On the held-out benchmark's tuning
scenes the same object came back at distances 0.03-0.22, two different objects of one class
(the look-alike trucks) were at 0.25 or more, and objects of different classes from 0.20.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from subscene.tracking.merge import MergeOptions, _State


def _end_and_start(st: _State, root: int) -> tuple[int, int, int, int]:
    """First frame, last frame, and the input IDs that own the root's first and last box."""
    frames = st.rows[root]
    first, last = min(frames), st.last[root]
    return first, last, int(st.ids[frames[first]]), int(st.ids[frames[last]])


def reid_candidates(st: _State, classes: dict[int, str], opts: MergeOptions
                    ) -> list[tuple[float, int, int, int]]:
    """(distance, A, B, B's first frame) of every pair that may be joined now."""
    ends = {r: _end_and_start(st, r) for r in st.roots()}
    pairs = [(a, b) for a in ends for b in ends
             if a != b and 0 < ends[b][0] - ends[a][1] <= opts.reid_gap
             and classes.get(ends[a][3]) == classes.get(ends[b][2])]
    if not pairs:
        return []
    ended = np.array([ends[a][3] for a, _ in pairs])
    started = np.array([ends[b][2] for _, b in pairs])
    dist = st.embeddings.end_to_start_distance(ended, started)
    return sorted((float(d), a, b, ends[b][0]) for d, (a, b) in zip(dist, pairs, strict=True)
                  if d <= opts.reid_distance)  # NaN (no embedding) never joins


def join_on_appearance(st: _State, classes: dict[int, str], opts: MergeOptions,
                       merges: list[tuple[int, int, int, int, float]]) -> None:
    """Join the closest pair, then look again, until none is left; log each join with its
    frame gap and ``iou`` NaN (no overlap was scored)."""
    if st.embeddings is None:
        return
    while cands := reid_candidates(st, classes, opts):
        _, a, b, frame = cands[0]
        gap = frame - st.last[a]
        keep, drop = st.union(a, b)
        merges.append((drop, keep, gap, frame, float("nan")))
