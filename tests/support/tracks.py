"""Tracks written by hand: one ID following given boxes, as ``subscene merge`` writes them."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import pandas as pd


def one_track(boxes: Sequence[Sequence[float]], track_id: int = 7,
              frames: Iterable[int] | None = None) -> pd.DataFrame:
    """MOT rows of one track: on frame ``f`` (1-based) the box ``boxes[f - 1]``; every frame
    of ``boxes`` unless ``frames`` names fewer."""
    frames = frames or range(1, len(boxes) + 1)
    return pd.DataFrame([
        {"frame": f, "id": track_id, "left": boxes[f - 1][0], "top": boxes[f - 1][1],
         "width": boxes[f - 1][2], "height": boxes[f - 1][3], "conf": 1.0, "x": -1, "y": -1, "z": -1}
        for f in frames
    ])
