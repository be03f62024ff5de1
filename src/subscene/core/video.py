"""Frames of a source — a video file or a folder of images — with 1-based frame numbers.

Frame numbers and counts come from decoding, never from the container header: phone and
webcam files often claim a frame more (or fewer) than they hold, and a variable-frame-rate
file's header count is its duration times a nominal rate. A header count serves only as an
estimate (:attr:`VideoInfo.exact` says which one a :class:`VideoInfo` holds).

Rotation metadata (portrait phone video) is applied: OpenCV 4's FFmpeg reader rotates frames
upright when ``CAP_PROP_ORIENTATION_AUTO`` is on, which is its default; we switch it on
explicitly so that a build with another default still gives upright frames. Widths and
heights are those of the upright frames.

A folder of images is a source too (photo sets): the images, in natural name order
(``img2`` before ``img10``), are frames 1..N. Photos are read with their EXIF orientation
applied. All must have the size of the first.

Everything streams: one decoded frame at a time is held, whatever the length of the video.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from subscene.core import vocab
from subscene.core.errors import InputError

IMAGE_SUFFIXES = frozenset(vocab.IMAGE_SUFFIXES)


@dataclass(frozen=True)
class VideoInfo:
    path: Path
    width: int
    """width of the (upright) frames"""
    height: int
    fps: float
    """nominal frame rate from the container (30 for image folders); a variable-frame-rate
    video has none, so nothing in subscene relies on it"""
    n_frames: int
    """number of frames: decoded when ``exact``, else the container's estimate"""
    exact: bool
    header_frames: int
    """the count the container header claims (equals ``n_frames`` for image folders)"""
    rotation: int = 0
    """degrees of rotation metadata that was applied to make frames upright"""

    @property
    def is_folder(self) -> bool:
        return self.path.is_dir()


def _natural_key(name: str) -> list[object]:
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def list_images(folder: str | Path) -> list[Path]:
    """Image files of ``folder`` in natural name order (hidden files and others ignored)."""
    folder = Path(folder)
    files = [p for p in folder.iterdir()
             if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in IMAGE_SUFFIXES]
    return sorted(files, key=lambda p: _natural_key(p.name))


def _check(path: str | Path) -> Path:
    path = Path(path)
    if not path.exists():
        raise InputError(f"video not found: {path}")
    if not (path.is_file() or path.is_dir()):
        raise InputError(f"video path is neither a file nor a folder of images: {path}")
    return path


def _open(path: Path) -> cv2.VideoCapture:
    cap = cv2.VideoCapture(str(path))
    # Upright frames from rotation metadata; on by default in OpenCV 4.x's FFmpeg backend,
    # set here so that a reader with another default does not hand out sideways frames.
    cap.set(cv2.CAP_PROP_ORIENTATION_AUTO, 1)
    return cap


def _read_image(path: Path, index: int, size: tuple[int, int] | None) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)  # applies the EXIF orientation
    if img is None:
        raise InputError(f"{path}: frame {index} of the image folder could not be read as an "
                         "image; remove or replace the file")
    if size is not None and (img.shape[1], img.shape[0]) != size:
        raise InputError(f"{path}: frame {index} is {img.shape[1]}x{img.shape[0]} but the first "
                         f"image of the folder is {size[0]}x{size[1]}; all images of a source "
                         "must have one size (resize them, or split the folder)")
    return img


def _folder_info(path: Path) -> VideoInfo:
    files = list_images(path)
    if not files:
        raise InputError(f"{path} is a folder without images ({', '.join(sorted(IMAGE_SUFFIXES))}); "
                         "give a video file or a folder of photos")
    first = _read_image(files[0], 1, None)
    h, w = first.shape[:2]
    return VideoInfo(path=path, width=w, height=h, fps=30.0, n_frames=len(files), exact=True,
                     header_frames=len(files))


@lru_cache(maxsize=32)
def _count_decoded(path: str, size: int, mtime_ns: int) -> int:
    """Frames that decode (size and mtime key the cache, so a rewritten file is recounted)."""
    cap = _open(Path(path))
    try:
        n = 0
        while cap.grab():
            n += 1
    finally:
        cap.release()
    return n


def count_frames(path: str | Path) -> int:
    """The number of frames of ``path`` that decode (one pass over a video, cached)."""
    path = _check(path)
    if path.is_dir():
        return len(list_images(path))
    st = path.stat()
    return _count_decoded(str(path.resolve()), st.st_size, st.st_mtime_ns)


def probe(path: str | Path, exact: bool = True) -> VideoInfo:
    """Size, rate and frame count of a video file or image folder.

    ``exact=False`` skips the counting pass over a video and reports the header's estimate
    (good for progress messages and for spreading samples; not for saying a frame is missing).
    """
    path = _check(path)
    if path.is_dir():
        return _folder_info(path)
    cap = _open(path)
    try:
        ok, frame = cap.read() if cap.isOpened() else (False, None)
        if not ok or frame is None:
            raise InputError(
                f"cannot decode {path} as a video (OpenCV/FFmpeg read no frame); "
                "check that it is an mp4/avi/mov file (or a folder of images) and not empty "
                "or truncated"
            )
        header = max(0, int(cap.get(cv2.CAP_PROP_FRAME_COUNT)))
        fps = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0
        rotation = int(cap.get(cv2.CAP_PROP_ORIENTATION_META)) % 360
        h, w = frame.shape[:2]
    finally:
        cap.release()
    n = count_frames(path) if exact else max(header, 1)
    return VideoInfo(path=path, width=w, height=h, fps=fps, n_frames=n, exact=exact,
                     header_frames=header, rotation=rotation)


def require_frames(path: str | Path, last: int, what: str) -> VideoInfo:
    """Raise an InputError naming ``what`` when frame ``last`` does not decode in ``path``.

    The header is only used to skip the counting pass when ``last`` is well inside it.
    """
    info = probe(path, exact=False)
    if info.is_folder or last > 0.9 * info.n_frames:
        info = probe(path, exact=True)
    if last > info.n_frames:
        raise InputError(f"{what}: frame {last}, but {path} has only {info.n_frames} frames "
                         f"(decoded{'' if info.is_folder else f'; its header says {info.header_frames}'}); "
                         "is this the right video?")
    return info


def iter_frames(path: str | Path, stride: int = 1) -> Iterator[tuple[int, np.ndarray]]:
    """Yield ``(frame_number, bgr_image)`` with 1-based frame numbers, every ``stride``-th frame."""
    path = _check(path)
    if path.is_dir():
        files = list_images(path)
        size = None
        for i in range(0, len(files), stride):
            img = _read_image(files[i], i + 1, size)
            size = size or (img.shape[1], img.shape[0])
            yield i + 1, img
        return
    probe(path, exact=False)  # a clear error for a file that is not a video
    cap = _open(path)
    try:
        idx = 0
        while cap.grab():
            idx += 1
            if (idx - 1) % stride:
                continue
            ok, frame = cap.retrieve()
            if not ok:
                raise InputError(f"{path}: frame {idx} could not be decoded")
            yield idx, frame
    finally:
        cap.release()


def read_frames(path: str | Path, frames: Iterable[int], missing: str = "error",
                transform: Callable[[np.ndarray], np.ndarray] | None = None,
                ) -> dict[int, np.ndarray]:
    """Read the given 1-based frames in one sequential pass (seeking is unreliable in mp4).

    ``missing="skip"`` leaves out frames past the end (the caller spread them over a header
    estimate); ``"error"`` names them in an InputError. ``transform`` is applied to each
    frame as it is decoded, so only its (smaller) results are held.
    """
    keep = transform or (lambda img: img)
    wanted = {int(f) for f in frames}
    out: dict[int, np.ndarray] = {}
    if not wanted:
        return out
    path = _check(path)
    if path.is_dir():
        files = list_images(path)
        size = None
        for f in sorted(wanted):
            if 1 <= f <= len(files):
                img = _read_image(files[f - 1], f, size)
                size = size or (img.shape[1], img.shape[0])
                out[f] = keep(img)
    else:
        last = max(wanted)
        for idx, frame in iter_frames(path):
            if idx in wanted:
                out[idx] = keep(frame)
            if idx >= last:
                break
    gone = sorted(wanted - set(out))
    if gone and missing == "error":
        n = count_frames(path)
        raise InputError(f"{path}: frames {gone[:5]}{'…' if len(gone) > 5 else ''} are past the "
                         f"end of the video ({n} frames decode)")
    return out
