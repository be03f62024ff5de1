"""Reading frames from a video with errors that name the file and the frame."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from subscene.core.errors import InputError


@dataclass(frozen=True)
class VideoInfo:
    path: Path
    width: int
    height: int
    fps: float
    n_frames: int


def probe(path: str | Path) -> VideoInfo:
    path = Path(path)
    if not path.exists():
        raise InputError(f"video not found: {path}")
    if not path.is_file():
        raise InputError(f"video path is not a file: {path}")
    cap = cv2.VideoCapture(str(path))
    try:
        ok, frame = cap.read() if cap.isOpened() else (False, None)
        if not ok or frame is None:
            raise InputError(
                f"cannot decode {path} as a video (OpenCV/FFmpeg read no frame); "
                "check that it is an mp4/avi/mov file and not empty or truncated"
            )
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0
        h, w = frame.shape[:2]
    finally:
        cap.release()
    return VideoInfo(path=path, width=w, height=h, fps=fps, n_frames=max(n, 1))


def iter_frames(path: str | Path, stride: int = 1) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(frame_number, bgr_image)`` with 1-based frame numbers, every ``stride``-th frame."""
    info = probe(path)
    cap = cv2.VideoCapture(str(info.path))
    try:
        idx = 0
        while True:
            ok = cap.grab()
            if not ok:
                break
            idx += 1
            if (idx - 1) % stride:
                continue
            ok, frame = cap.retrieve()
            if not ok:
                raise InputError(f"{info.path}: frame {idx} could not be decoded")
            yield idx, frame
    finally:
        cap.release()


def read_frames(path: str | Path, frames: set[int] | list[int]) -> dict[int, np.ndarray]:
    """Read the given 1-based frames in one sequential pass (seeking is unreliable in mp4)."""
    wanted = set(int(f) for f in frames)
    out: dict[int, np.ndarray] = {}
    if not wanted:
        return out
    last = max(wanted)
    for idx, frame in iter_frames(path):
        if idx in wanted:
            out[idx] = frame
        if idx >= last:
            break
    missing = sorted(wanted - set(out))
    if missing:
        raise InputError(f"{path}: frames {missing[:5]}{'…' if len(missing) > 5 else ''} are past the end of the video")
    return out
