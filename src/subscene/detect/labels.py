"""Training labels without hand work.

* **Controlled videos** (the paper's set-up: the object on a turntable before a black
  background): every pixel brighter than the background is the object, so each frame gives
  an exact box and a pixel mask. :func:`controlled_crops` cuts the object out of every
  ``step``-th frame (crop + mask), ready to be pasted onto other backgrounds.
* **MOTChallenge files** (``gt.txt`` or boxes a user drew) with a class per ID:
  :func:`mot_frames` gives whole frames with their labelled boxes.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from subscene.core.errors import InputError
from subscene.core.mot import read_mot
from subscene.core.video import iter_frames

logger = logging.getLogger(__name__)


@dataclass
class Crop:
    """One view of an object cut out of a controlled frame."""

    rgb: np.ndarray  # (h, w, 3) uint8, BGR like every OpenCV frame
    mask: np.ndarray  # (h, w) uint8, 255 = object
    cls: int
    source: str  # "video:frame", for messages
    frame_scale: float = 1.0  # crop pixels per frame pixel (crops are shrunk to max_side)


@dataclass
class LabelledFrame:
    """A whole frame with its boxes (left, top, width, height) and class indices."""

    bgr: np.ndarray
    boxes: np.ndarray  # (N, 4) float
    classes: np.ndarray  # (N,) int
    source: str


def object_mask(bgr: np.ndarray, threshold: int, min_area: float) -> np.ndarray:
    """Pixels of the object before a black background (uint8 0/255).

    A pixel is the object when any channel exceeds ``threshold``. Dark texture spots inside
    the object are filled by a closing, and specks smaller than ``min_area`` (fraction of the
    image) are dropped, so only the object's own blobs remain.
    """
    fg = (bgr.max(axis=2) > threshold).astype(np.uint8)
    k = max(3, int(round(min(bgr.shape[:2]) / 120)) | 1)
    fg = cv2.morphologyEx(fg, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area * fg.size
    return np.where(keep[lab], 255, 0).astype(np.uint8)


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """Tight box (left, top, width, height) of a mask's non-zero pixels, None if empty."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if not len(rows):
        return None
    return int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1), int(rows[-1] - rows[0] + 1)


def controlled_crops(video: str | Path, cls: int, step: int = 1, threshold: int = 40,
                     min_area: float = 0.0005, max_side: int = 320) -> list[Crop]:
    """Object crops of a controlled (black background) video, one per ``step``-th frame.

    Crops are shrunk so their longer side is at most ``max_side`` (the network input is
    smaller than that anyway), which keeps hundreds of views in a few MB. A frame where the
    object touches the image border is skipped: the crop would teach a cut-off object as
    whole.
    """
    video = Path(video)
    crops: list[Crop] = []
    for frame, bgr in iter_frames(video, step):
        mask = object_mask(bgr, threshold, min_area)
        box = mask_box(mask)
        if box is None:
            continue
        left, top, w, h = box
        H, W = mask.shape
        if left == 0 or top == 0 or left + w >= W or top + h >= H:
            continue
        rgb = bgr[top:top + h, left:left + w]
        m = mask[top:top + h, left:left + w]
        s = min(1.0, max_side / max(w, h))
        if s < 1.0:
            size = (max(1, round(w * s)), max(1, round(h * s)))
            rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
            m = cv2.resize(m, size, interpolation=cv2.INTER_NEAREST)
        crops.append(Crop(np.ascontiguousarray(rgb), np.ascontiguousarray(m), cls,
                          f"{video}:{frame}", s))
    if not crops:
        raise InputError(f"{video}: no object found before a black background (no pixel above "
                         f"grey level {threshold}); is this a controlled video? For other footage "
                         "give MOTChallenge boxes with --mot")
    return crops


def parse_class_map(text: str, what: str) -> dict[int, str]:
    """``"1=truck,2=car"`` -> ``{1: "truck", 2: "car"}`` (MOT IDs to class names)."""
    out: dict[int, str] = {}
    for item in text.split(","):
        if not item.strip():
            continue
        key, sep, name = item.partition("=")
        try:
            tid = int(key)
        except ValueError:
            tid = None
        if not sep or tid is None or not name.strip():
            raise InputError(f"{what}: {item!r} should be ID=CLASS, e.g. 1=truck,2=car")
        out[tid] = name.strip()
    if not out:
        raise InputError(f"{what}: give at least one ID=CLASS pair, e.g. 1=truck")
    return out


def mot_frames(video: str | Path, mot: str | Path, id_classes: dict[int, int],
               step: int = 1, max_side: int = 640) -> list[LabelledFrame]:
    """Frames of ``video`` that ``mot`` labels, with boxes of the IDs in ``id_classes``.

    Rows of IDs not in ``id_classes`` are ignored; frames without any listed ID are skipped
    (they may hold unlabelled objects, so they cannot serve as negatives).
    """
    video, mot = Path(video), Path(mot)
    df = read_mot(mot)
    df = df[df["id"].isin(list(id_classes))]
    if not len(df):
        raise InputError(f"{mot}: no rows with the IDs {sorted(id_classes)}; check the ID=CLASS "
                         "pairs against the file's second column")
    by_frame = {int(f): g for f, g in df.groupby("frame")}
    out: list[LabelledFrame] = []
    for frame, bgr in iter_frames(video, step):
        g = by_frame.get(frame)
        if g is None:
            continue
        boxes = g[["left", "top", "width", "height"]].to_numpy(float)
        s = min(1.0, max_side / max(bgr.shape[:2]))
        if s < 1.0:  # kept in memory for the whole training: no bigger than the input needs
            bgr = cv2.resize(bgr, (round(bgr.shape[1] * s), round(bgr.shape[0] * s)),
                             interpolation=cv2.INTER_AREA)
            boxes = boxes * s
        classes = np.array([id_classes[int(i)] for i in g["id"]], dtype=int)
        out.append(LabelledFrame(bgr, boxes, classes, f"{video}:{frame}"))
    if not out:
        raise InputError(f"{mot}: its frames {min(by_frame)}..{max(by_frame)} are not in {video}")
    return out
