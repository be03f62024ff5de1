"""``motion``: class-agnostic boxes around what moves in front of a static camera (no weights).

Meant for turntable footage: the camera and the wall/table are still, the object on the disc
turns. A median background model would absorb an object that never leaves its place, so we
use a symmetric frame difference instead: a pixel of frame t moves when it differs from both
frame t-g and frame t+g (the AND localises the object at t rather than its trail; the first
and last frames use two frames on one side). Morphology
closes the moving pixels into blobs, holes are filled, and each large enough blob (after
merging blobs whose boxes touch) is one box labelled ``object``. The score is the blob's fill
of its box. A textured turntable disc also moves and ends up inside the object's box; a
moving camera (orbit footage) makes everything move, so use a network backend there.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from ..video import iter_frames, probe, read_frames
from .common import Backend, DetectOptions, FrameDetections

logger = logging.getLogger(__name__)

WORK_SIDE = 640  # pixels: long side the difference images are computed at (speed, noise)
GAP_CANDIDATES = (2, 3, 4, 6, 8, 12, 16)


def merge_touching(boxes: list[list[float]], margin: float) -> list[list[float]]:
    """Union boxes (x1,y1,x2,y2) whose margin-grown extents overlap, until none do."""
    boxes = [list(b) for b in boxes]
    merged = True
    while merged and len(boxes) > 1:
        merged = False
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                a, b = boxes[i], boxes[j]
                if (a[0] - margin < b[2] and b[0] - margin < a[2]
                        and a[1] - margin < b[3] and b[1] - margin < a[3]):
                    boxes[i] = [min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3])]
                    boxes.pop(j)
                    merged = True
                    break
            if merged:
                break
    return boxes


class MotionBackend(Backend):
    name = "motion"
    default_threshold = 0.0

    def __init__(self, opts: DetectOptions) -> None:
        super().__init__(opts)

    def _prep(self, bgr: np.ndarray, scale: float) -> np.ndarray:
        g = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        if scale != 1.0:
            g = cv2.resize(g, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        # Blurring first keeps codec noise and sensor grain below the threshold.
        return cv2.GaussianBlur(g, (5, 5), 0).astype(np.int16)

    def foreground(self, cur: np.ndarray, prev: np.ndarray | None,
                   nxt: np.ndarray | None) -> np.ndarray:
        diffs = [np.abs(cur - o) for o in (prev, nxt) if o is not None]
        if not diffs:
            return np.zeros(cur.shape, dtype=np.uint8)
        d = np.minimum(diffs[0], diffs[1]) if len(diffs) == 2 else diffs[0]
        return (d > self.opts.motion_threshold).astype(np.uint8) * 255

    def boxes(self, fg: np.ndarray, scale: float) -> FrameDetections:
        h, w = fg.shape
        diag = float(np.hypot(h, w))
        k = max(5, int(round(0.03 * diag)) | 1)
        fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        fg = cv2.morphologyEx(fg, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
        contours, _ = cv2.findContours(fg, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        filled = np.zeros_like(fg)
        cv2.drawContours(filled, contours, -1, 255, thickness=cv2.FILLED)
        n, _, stats, _ = cv2.connectedComponentsWithStats(filled, connectivity=8)
        min_area = self.opts.motion_min_area * h * w
        raw = [[s[0], s[1], s[0] + s[2], s[1] + s[3]] for s in stats[1:n] if s[4] >= min_area]
        merged = merge_touching(raw, margin=k)
        out_boxes, scores = [], []
        for x1, y1, x2, y2 in merged:
            area = max(1.0, (x2 - x1) * (y2 - y1))
            fill = float(np.count_nonzero(filled[int(y1):int(y2), int(x1):int(x2)])) / area
            out_boxes.append([x1 / scale, y1 / scale, (x2 - x1) / scale, (y2 - y1) / scale])
            scores.append(min(1.0, fill))
        if not out_boxes:
            return FrameDetections.empty()
        return FrameDetections(np.asarray(out_boxes, float), np.asarray(scores, float),
                               np.zeros(len(scores), dtype=int), ["object"] * len(scores))

    def choose_gap(self, video: Path, n_frames: int, scale: float) -> int:
        """Smallest frame gap at which the moving area has (nearly) stopped growing.

        A slowly turning object changes little between neighbouring frames, so its blob is
        only its rim; far-apart frames see the whole object changed. The changed fraction
        grows with the gap and saturates once the object has turned or moved enough: take
        the knee, measured on a few frames spread over the video.
        """
        cands = [g for g in GAP_CANDIDATES if g < n_frames] or [1]
        starts = np.linspace(1, max(1, n_frames - cands[-1]), num=min(5, n_frames)).astype(int)
        wanted = {int(t) + g for t in starts for g in [0, *cands] if int(t) + g <= n_frames}
        frames = {f: self._prep(img, scale) for f, img in read_frames(video, wanted).items()}
        changed = []
        for g in cands:
            vals = [float(np.mean(np.abs(frames[t] - frames[t + g]) > self.opts.motion_threshold))
                    for t in map(int, starts) if t + g in frames]
            changed.append(float(np.mean(vals)) if vals else 0.0)
        best = max(changed)
        gap = next(g for g, c in zip(cands, changed, strict=True) if c >= 0.8 * best)
        logger.info("motion: frame gap %d (changed fraction by gap %s)", gap,
                    ", ".join(f"{g}:{c:.3f}" for g, c in zip(cands, changed, strict=True)))
        return gap

    def run(self, video: Path) -> Iterator[tuple[int, FrameDetections]]:
        info = probe(video)
        scale = min(1.0, WORK_SIDE / max(info.width, info.height))
        stride = self.opts.stride
        g = self.opts.motion_gap or self.choose_gap(video, info.n_frames, scale)
        window: deque[tuple[int, np.ndarray]] = deque(maxlen=4 * g + 1)

        def decide(center: int, off_a: int, off_b: int) -> tuple[int, FrameDetections]:
            frames = dict(window)
            fg = self.foreground(frames[center], frames.get(center + off_a), frames.get(center + off_b))
            return center, self.boxes(fg, scale)

        # Frame t is compared with t-g and t+g. The first and last g frames lack one side, and a
        # single difference also marks where the object will be (a trail), so they are compared
        # with two frames on the side they have: t+g and t+2g, or t-g and t-2g.
        last, done = 0, set()
        for frame, bgr in iter_frames(video):
            window.append((frame, self._prep(bgr, scale)))
            last = frame
            center = frame - g
            if center > g and (center - 1) % stride == 0:
                done.add(center)
                yield decide(center, -g, g)
            center = frame - 2 * g
            if 1 <= center <= g and (center - 1) % stride == 0:
                done.add(center)
                yield decide(center, g, 2 * g)
        for center in range(max(1, last - 4 * g), last + 1):
            if center in done or (center - 1) % stride:
                continue
            # the window still holds every frame from last-4g on
            yield decide(center, -g, -2 * g) if center > 2 * g else decide(center, -g, g)
