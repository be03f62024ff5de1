"""Box geometry: the one intersection-over-union of the project.

Boxes are MOTChallenge ``left, top, width, height`` in pixels. Every stage that compares boxes
(track's overlap metric, merge, objects, gantt, metrics) calls :func:`box_iou` or
:func:`pairwise_iou`, so a box with no area or two boxes that only touch give the same answer
everywhere: 0.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def box_iou(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """IoU of box ``a[..., :]`` with box ``b[..., :]``, element by element.

    ``a`` and ``b`` are ``(..., 4)`` arrays that broadcast against each other (two single
    boxes give a 0-d array; ``float()`` it). Boxes that do not overlap, or whose union has no
    area, score 0.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape[-1:] != (4,) or b.shape[-1:] != (4,):
        raise ValueError(f"boxes must end in 4 values (left, top, width, height): {a.shape}, {b.shape}")
    ax0, ay0, aw, ah = np.moveaxis(a, -1, 0)
    bx0, by0, bw, bh = np.moveaxis(b, -1, 0)
    iw = np.clip(np.minimum(ax0 + aw, bx0 + bw) - np.maximum(ax0, bx0), 0.0, None)
    ih = np.clip(np.minimum(ay0 + ah, by0 + bh) - np.maximum(ay0, by0), 0.0, None)
    inter = iw * ih
    union = aw * ah + bw * bh - inter
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(union > 0, inter / union, 0.0)


def pairwise_iou(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """``(N, M)`` IoU of every box of ``a`` (N, 4) with every box of ``b`` (M, 4)."""
    a = np.asarray(a, dtype=float).reshape(-1, 4)
    b = np.asarray(b, dtype=float).reshape(-1, 4)
    return box_iou(a[:, None, :], b[None, :, :])
