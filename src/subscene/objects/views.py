"""Which frames of an object's lifetime become its views.

Uniform sampling spaces views evenly in time. On a turntable that is evenly in angle, but
not evenly in how much of the object two neighbouring views share: a banana seen end-on
changes more per degree than seen from the side, and an object passing behind a pillar loses
most of its visible texture for a while. There neighbouring views share few features, the
view graph thins out to a few weak pairs, and global SfM's relative poses across them fail
(the demo banana's GLOMAP model deformed or split at its end-on views at 60 samples; with
views added there it registered all of them within 4 mm of the true camera path).

:func:`added_frames` finds those gaps from the verified SIFT matches of each pair of
neighbouring samples (:func:`view_features`, :func:`shared_matches`) and adds frames in them.
"""

from __future__ import annotations

from itertools import pairwise

import cv2
import numpy as np

# Long side the masked crops are matched at: enough detail for SIFT on a box of a 640x480
# demo frame, and bounded time on a 4K one.
MATCH_SIDE = 640
MATCH_FEATURES = 2000
RATIO = 0.8
# Epipolar distance (pixels at MATCH_SIDE) of a verified match.
RANSAC_PX = 2.0

Features = tuple[np.ndarray, np.ndarray | None]  # keypoint xy (n, 2), descriptors (n, 128)


def sample_frames(frames: np.ndarray, n: int) -> np.ndarray:
    """``n`` frames spread uniformly over the sorted ``frames`` (all of them when fewer)."""
    frames = np.unique(np.asarray(frames, dtype=int))
    if len(frames) <= n:
        return frames
    idx = np.round(np.linspace(0, len(frames) - 1, n)).astype(int)
    return frames[np.unique(idx)]


def view_features(image: np.ndarray, mask: np.ndarray) -> Features:
    """SIFT keypoints and descriptors of the kept pixels of one view (any image size)."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return np.zeros((0, 2), np.float32), None
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    crop = image[y0:y1, x0:x1]
    grey = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY) if crop.ndim == 3 else crop
    keep = mask[y0:y1, x0:x1]
    scale = min(1.0, MATCH_SIDE / max(grey.shape))
    if scale < 1.0:
        size = (max(1, round(grey.shape[1] * scale)), max(1, round(grey.shape[0] * scale)))
        grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
        keep = cv2.resize(keep, size, interpolation=cv2.INTER_NEAREST)
    kp, desc = cv2.SIFT_create(nfeatures=MATCH_FEATURES).detectAndCompute(grey, keep)
    xy = np.array([k.pt for k in kp], np.float32).reshape(-1, 2)
    return xy, desc


def shared_matches(a: Features, b: Features) -> int:
    """SIFT matches of two views that pass the ratio test and a fundamental-matrix RANSAC."""
    (xa, da), (xb, db) = a, b
    if da is None or db is None or len(da) < 2 or len(db) < 2:
        return 0
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(da, db, k=2)
    good = [m for m, n in (p for p in pairs if len(p) == 2) if m.distance < RATIO * n.distance]
    if len(good) < 8:
        return 0
    pa = xa[[m.queryIdx for m in good]]
    pb = xb[[m.trainIdx for m in good]]
    _, inliers = cv2.findFundamentalMat(pa, pb, cv2.FM_RANSAC, RANSAC_PX, 0.999)
    return 0 if inliers is None else int(inliers.sum())


def added_frames(samples: list[int], candidates: np.ndarray, matches: list[int],
                 share: float) -> list[int]:
    """Frames to add between neighbouring ``samples`` that share few features.

    ``matches[i]`` is :func:`shared_matches` of ``samples[i]`` and ``samples[i + 1]``. A gap
    whose count is under ``share`` times the median of all gaps gets the frame of
    ``candidates`` (the frames the object is tracked on) nearest its middle. One frame per
    gap: views much closer than the uniform spacing add little, and near-identical pairs
    made GLOMAP's focal-length calibration fail on the multi demo's truck. With ``share`` at
    most 1 under half of the gaps qualify, so under half as many frames as samples are
    added; ``share`` 0 adds none.
    """
    if share <= 0 or len(samples) < 3 or not matches:
        return []
    target = share * float(np.median(matches))
    candidates = np.unique(np.asarray(candidates, dtype=int))
    added: list[int] = []
    for i, (a, b) in enumerate(pairwise(samples)):
        if matches[i] >= target:
            continue
        inside = candidates[(candidates > a) & (candidates < b)]
        if len(inside):
            added.append(int(inside[np.abs(2 * inside - (a + b)).argmin()]))
    return sorted(added)
