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

from subscene.core.video import iter_frames, probe, read_frames
from subscene.detect.common import Backend, DetectOptions, FrameDetections

logger = logging.getLogger(__name__)

WORK_SIDE = 640  # pixels: long side the difference images are computed at (speed, noise)
GAP_CANDIDATES = (2, 3, 4, 6, 8, 12, 16)
# Blobs at the same height with a gap of up to SPLIT_GAP closing kernels are one object behind
# a thin occluder (see join_split).
SPLIT_GAP = 3.0
SPLIT_OVERLAP = 0.5
FRAGMENT = 0.2  # smallest blob kept as part of a larger one, as a fraction of the min area


Box = list[float]  # x1, y1, x2, y2, area of the moving pixels inside


def _union_while(boxes: list[Box], joins) -> list[Box]:
    """Union pairs of boxes for which ``joins(a, b)`` holds, until no pair does."""
    boxes = [list(b) for b in boxes]
    merged = True
    while merged and len(boxes) > 1:
        merged = False
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                a, b = boxes[i], boxes[j]
                if joins(a, b):
                    boxes[i] = [min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]),
                                max(a[3], b[3]), a[4] + b[4]]
                    boxes.pop(j)
                    merged = True
                    break
            if merged:
                break
    return boxes


def merge_touching(boxes: list[Box], margin: float) -> list[Box]:
    """Union boxes whose margin-grown extents overlap, until none do."""
    return _union_while(boxes, lambda a, b: (a[0] - margin < b[2] and b[0] - margin < a[2]
                                             and a[1] - margin < b[3] and b[1] - margin < a[3]))


def join_split(boxes: list[Box], max_gap: float, min_overlap: float) -> list[Box]:
    """Union boxes that look like one object cut in two by a thin occluder.

    A post in front of a turning object splits its moving blob into a left and a right part
    at the same height (a rail or shelf edge: a top and a bottom part), and the object moves
    least near its axis, right behind the post, which widens the cut. Two objects side by side
    are farther apart. Joined: a gap of at most ``max_gap`` along one axis and an overlap of at
    least ``min_overlap`` of the smaller extent along the other.
    """
    def split_pair(a: Box, b: Box) -> bool:
        for ax in (0, 1):
            o = 1 - ax  # the other axis
            gap = max(a[ax], b[ax]) - min(a[ax + 2], b[ax + 2])
            inter = min(a[o + 2], b[o + 2]) - max(a[o], b[o])
            smaller = min(a[o + 2] - a[o], b[o + 2] - b[o])
            if gap <= max_gap and smaller > 0 and inter >= min_overlap * smaller:
                return True
        return False

    return _union_while(boxes, split_pair)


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
                   nxt: np.ndarray | None, near: list[np.ndarray] | None = None) -> np.ndarray:
        """Pixels of ``cur`` that differ from both ``prev`` and ``nxt`` (and, given ``near``,
        lie close to a pixel that changed between ``cur`` and one of the ``near`` frames)."""
        diffs = [np.abs(cur - o) for o in (prev, nxt) if o is not None]
        if not diffs:
            return np.zeros(cur.shape, dtype=np.uint8)
        d = np.minimum(diffs[0], diffs[1]) if len(diffs) == 2 else diffs[0]
        fg = (d > self.opts.motion_threshold).astype(np.uint8) * 255
        if near:
            # Ghost: an object present at t-g and t+g but gone at t (it left the view, or was
            # carried away and back) differs from both, yet nothing changes around t. A real
            # object changes at least at its rim; growing that change by the closing kernel
            # keeps its whole blob while a ghost's blob vanishes.
            recent = np.zeros(cur.shape, dtype=bool)
            for o in near:
                recent |= np.abs(cur - o) > self.opts.motion_threshold
            h, w = cur.shape
            k = max(5, int(round(0.03 * float(np.hypot(h, w)))) | 1)
            recent = cv2.dilate(recent.astype(np.uint8), cv2.getStructuringElement(
                cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1)))
            fg &= recent * 255
        return fg

    def boxes(self, fg: np.ndarray, scale: float) -> FrameDetections:
        h, w = fg.shape
        diag = float(np.hypot(h, w))
        k = max(5, int(round(0.03 * diag)) | 1)
        # Close before opening: a slowly turning object moves in sparse speckles that an
        # opening alone would erase; isolated specks of noise still go.
        small = np.ones((3, 3), np.uint8)
        fg = cv2.morphologyEx(cv2.morphologyEx(fg, cv2.MORPH_CLOSE, small), cv2.MORPH_OPEN, small)
        fg = cv2.morphologyEx(fg, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
        contours, _ = cv2.findContours(fg, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        filled = np.zeros_like(fg)
        cv2.drawContours(filled, contours, -1, 255, thickness=cv2.FILLED)
        n, _, stats, _ = cv2.connectedComponentsWithStats(filled, connectivity=8)
        min_area = self.opts.motion_min_area * h * w
        # A slowly turning part moves in sparse patches: fragments count towards the blob they
        # touch, and only the whole blob has to be large enough.
        raw = [[s[0], s[1], s[0] + s[2], s[1] + s[3], s[4]] for s in stats[1:n]
               if s[4] >= FRAGMENT * min_area]
        blobs = [b for b in merge_touching(raw, margin=k) if b[4] >= min_area]
        merged = join_split(blobs, max_gap=SPLIT_GAP * k, min_overlap=SPLIT_OVERLAP)
        out_boxes, scores = [], []
        for x1, y1, x2, y2, _ in merged:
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
        # n_frames is the header's estimate: frames it promises past the end are skipped.
        # Prepared as decoded: 40 full 4K frames would hold a gigabyte.
        frames = read_frames(video, wanted, missing="skip",
                             transform=lambda img: self._prep(img, scale))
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
        info = probe(video, exact=False)
        scale = min(1.0, WORK_SIDE / max(info.width, info.height))
        stride = self.opts.stride
        g = self.opts.motion_gap or self.choose_gap(video, info.n_frames, scale)
        window: deque[tuple[int, np.ndarray]] = deque(maxlen=4 * g + 1)

        # Frames this close to t tell a ghost from an object (see foreground); g // 4 keeps
        # them closer than any useful comparison gap.
        h = max(1, g // 4)

        def decide(center: int, off_a: int, off_b: int) -> tuple[int, FrameDetections]:
            frames = dict(window)
            near = [frames[c] for c in (center - h, center + h) if c in frames]
            fg = self.foreground(frames[center], frames.get(center + off_a),
                                 frames.get(center + off_b), near if g > 1 else None)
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
