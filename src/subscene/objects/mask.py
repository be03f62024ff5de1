"""Sampling and masking (paper §3): one static subscene per merged object.

``subscene mask`` samples N frames uniformly over one object's lifetime and writes them
three ways, all with the same names (``{frame:06d}.jpg``): ``images/`` black outside the
padded box (the paper's subscene), ``masks/`` COLMAP masks (0 = ignore) and ``raw/`` the
untouched frames, so the raw, blackened and COLMAP-mask variants see exactly the same views.
Which merged IDs are objects is decided before, by ``subscene objects``
(:mod:`subscene.objects.objects`).
"""

from __future__ import annotations

import argparse
import logging
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from subscene.core.atomic import atomic_path
from subscene.core.errors import ConfigError, InputError
from subscene.core.mot import read_mot
from subscene.core.video import probe, read_frames

log = logging.getLogger(__name__)

REFINE_METHODS = ("none", "static", "grabcut")


@dataclass(frozen=True)
class MaskOptions:
    n_samples: int = 40
    """Frames sampled uniformly over the object's lifetime (the paper used 200)."""
    pad: float = 0.1
    """Box padding as a fraction of the box size, so that the object's silhouette survives."""
    refine: str = "none"
    """Refine the mask inside the padded box: 'static' drops pixels that match the static
    background (fixed camera only), 'grabcut' runs GrabCut seeded by the tracked box."""
    static_threshold: float = 18.0
    """'static': grey-level difference from the background that counts as the object."""
    jpeg_quality: int = 95

    def __post_init__(self) -> None:
        if self.n_samples < 2:
            raise ConfigError(f"mask n_samples must be >= 2, got {self.n_samples}")
        if not 0 <= self.pad <= 2:
            raise ConfigError(f"mask pad must be in [0, 2], got {self.pad}")
        if self.refine not in REFINE_METHODS:
            raise ConfigError(f"mask refine must be one of {REFINE_METHODS}, got {self.refine!r}")


@dataclass(frozen=True)
class MaskResult:
    images: Path
    masks: Path
    raw: Path
    frames_csv: Path
    n_images: int


def sample_frames(frames: np.ndarray, n: int) -> np.ndarray:
    """``n`` frames spread uniformly over the sorted ``frames`` (all of them when fewer)."""
    frames = np.unique(np.asarray(frames, dtype=int))
    if len(frames) <= n:
        return frames
    idx = np.round(np.linspace(0, len(frames) - 1, n)).astype(int)
    return frames[np.unique(idx)]


def padded_box(box: np.ndarray, pad: float, width: int, height: int) -> tuple[int, int, int, int]:
    left, top, w, h = (float(v) for v in box)
    x0 = int(np.floor(max(0.0, left - pad * w)))
    y0 = int(np.floor(max(0.0, top - pad * h)))
    x1 = int(np.ceil(min(float(width), left + w + pad * w)))
    y1 = int(np.ceil(min(float(height), top + h + pad * h)))
    return x0, y0, x1, y1


def box_mask(image: np.ndarray, box: tuple[int, int, int, int], refine: str,
             inner: np.ndarray) -> np.ndarray:
    """255 inside the kept region, 0 elsewhere."""
    h, w = image.shape[:2]
    mask = np.zeros((h, w), np.uint8)
    x0, y0, x1, y1 = box
    mask[y0:y1, x0:x1] = 255
    if refine == "grabcut" and (x1 - x0) > 8 and (y1 - y0) > 8:
        # GrabCut seeded by the tracked box: outside the padded box is sure background, the
        # tracked box is probable foreground; keeps the silhouette and drops background corners.
        gc = np.full((h, w), cv2.GC_BGD, np.uint8)
        gc[y0:y1, x0:x1] = cv2.GC_PR_BGD
        il, it, iw, ih = (int(round(v)) for v in inner)
        gc[max(it, 0):max(it + ih, 0), max(il, 0):max(il + iw, 0)] = cv2.GC_PR_FGD
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        try:
            cv2.grabCut(image, gc, None, bgd, fgd, 3, cv2.GC_INIT_WITH_MASK)
        except cv2.error as exc:
            log.warning("GrabCut failed (%s); keeping the box mask", exc)
            return mask
        fg = np.isin(gc, (cv2.GC_FGD, cv2.GC_PR_FGD))
        if fg.sum() > 0.05 * (x1 - x0) * (y1 - y0):
            refined = np.where(fg, 255, 0).astype(np.uint8)
            # Dilate slightly: SIFT needs the silhouette edge and a little context.
            mask = cv2.dilate(refined, np.ones((7, 7), np.uint8))
    return mask


def background_frames(n_frames: int, max_samples: int = 60) -> np.ndarray:
    """Frames, spread over the whole video, from which the static background is learnt."""
    return sample_frames(np.arange(1, n_frames + 1), max_samples)


def static_background(images: dict[int, np.ndarray], tracks: pd.DataFrame, pad: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel median of ``images`` (frame -> BGR) where no tracked box covers the pixel.

    Returns the background image and a mask of pixels that were ever uncovered (only there is
    the background known). With a fixed camera this is the second motion system the paper
    removes: a pixel inside an object's box that equals this background is not the object.
    """
    frames = sorted(images)
    height, width = images[frames[0]].shape[:2]
    # uint8 frames and a row-chunked median keep memory near one copy of the samples (a 4K
    # video would need gigabytes as one float stack).
    stack = np.stack([images[f] for f in frames])
    covered = np.zeros(stack.shape[:3], bool)
    by_frame = {f: g for f, g in tracks.groupby("frame")}
    for i, f in enumerate(frames):
        for box in by_frame.get(int(f), tracks.iloc[:0])[["left", "top", "width", "height"]].to_numpy(float):
            x0, y0, x1, y1 = padded_box(box, pad, width, height)
            covered[i, y0:y1, x0:x1] = True
    known = ~covered.all(axis=0)
    background = np.zeros(stack.shape[1:], np.float32)
    rows = 64
    with warnings.catch_warnings():
        # All-NaN columns (never uncovered) are expected; they are marked unknown below.
        warnings.simplefilter("ignore", RuntimeWarning)
        for y in range(0, stack.shape[1], rows):
            chunk = stack[:, y:y + rows].astype(np.float32)
            chunk[covered[:, y:y + rows]] = np.nan
            background[y:y + rows] = np.nanmedian(chunk, axis=0)
    background[~known] = 0
    return background, known


def static_mask(image: np.ndarray, background: np.ndarray, known: np.ndarray,
                box: tuple[int, int, int, int], threshold: float) -> np.ndarray:
    """255 where the padded box holds something other than the static background."""
    h, w = image.shape[:2]
    x0, y0, x1, y1 = box
    diff = np.abs(image.astype(np.float32) - background).max(axis=2)
    moving = (diff > threshold) | ~known
    region = np.zeros((h, w), np.uint8)
    region[y0:y1, x0:x1] = np.where(moving[y0:y1, x0:x1], 255, 0)
    # Texture of the object can match the background by chance: close small holes, then
    # keep a thin margin so SIFT sees the silhouette edge.
    region = cv2.morphologyEx(region, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    region = cv2.morphologyEx(region, cv2.MORPH_CLOSE, np.ones((9, 9), np.uint8))
    region = cv2.dilate(region, np.ones((5, 5), np.uint8))
    out = np.zeros((h, w), np.uint8)
    out[y0:y1, x0:x1] = region[y0:y1, x0:x1]
    return out


def sample_and_mask(video: str | Path, merged: str | Path, track_id: int, out: str | Path,
                    options: MaskOptions) -> MaskResult:
    """Write ``images/``, ``masks/``, ``raw/`` and ``frames.csv`` for one merged track."""
    out = Path(out)
    tracks = read_mot(merged)
    rows = tracks[tracks["id"] == int(track_id)].drop_duplicates("frame")
    if rows.empty:
        known = sorted(tracks["id"].unique().tolist())
        raise InputError(f"{merged}: no track with id {track_id} (ids present: {known[:20]})")
    # The header's frame count only spreads the background samples; frames it promises past
    # the end of the video are left out (phone files often claim one more than they hold).
    info = probe(video, exact=False)
    frames = sample_frames(rows["frame"].to_numpy(), options.n_samples)
    log.info("%s id %d: sampling %d of %d frames", video, track_id, len(frames), len(rows))
    bg_frames = background_frames(info.n_frames) if options.refine == "static" else np.array([], int)
    # One decoding pass serves the sampled views and the background samples.
    decoded = read_frames(video, sorted(set(frames.tolist()) | set(bg_frames.tolist())),
                          missing="skip")
    lost = [int(f) for f in frames if int(f) not in decoded]
    if lost:
        raise InputError(f"{merged}: id {track_id} is tracked on frames {lost[:5]} but {video} "
                         "has no such frames; were the tracks made from another video?")
    bg_frames = np.array([f for f in bg_frames if int(f) in decoded], int)
    images = {int(f): decoded[int(f)] for f in frames}
    by_frame = rows.set_index("frame")
    background = known = None
    if options.refine == "static":
        log.info("estimating the static background from %d frames", len(bg_frames))
        # Tight boxes: the padding is mostly background, and its pixels must be learnt.
        background, known = static_background({int(f): decoded[int(f)] for f in bg_frames},
                                               tracks, pad=0.0)
    del decoded
    records = []
    with atomic_path(out) as tmp:
        for sub in ("images", "masks", "raw"):
            (tmp / sub).mkdir(parents=True)
        params = [cv2.IMWRITE_JPEG_QUALITY, options.jpeg_quality]
        for i, frame in enumerate(frames, start=1):
            img = images[int(frame)]
            tracked = by_frame.loc[int(frame), ["left", "top", "width", "height"]].to_numpy(float)
            box = padded_box(tracked, options.pad, info.width, info.height)
            if background is not None:
                mask = static_mask(img, background, known, box, options.static_threshold)
            else:
                mask = box_mask(img, box, options.refine, tracked)
            name = f"{int(frame):06d}.jpg"
            masked = np.where(mask[..., None] > 0, img, 0).astype(np.uint8)
            for sub, data in (("images", masked), ("raw", img)):
                if not cv2.imwrite(str(tmp / sub / name), data, params):
                    raise InputError(f"could not write {out / sub / name}")
            cv2.imwrite(str(tmp / "masks" / f"{name}.png"), mask)
            records.append({"frame": int(frame), "image": name, "left": box[0], "top": box[1],
                            "width": box[2] - box[0], "height": box[3] - box[1]})
            if i % 50 == 0:
                log.info("  %d/%d frames written", i, len(frames))
        pd.DataFrame(records).to_csv(tmp / "frames.csv", index=False)
    return MaskResult(images=out / "images", masks=out / "masks", raw=out / "raw",
                      frames_csv=out / "frames.csv", n_images=len(records))


# --- CLI -------------------------------------------------------------------------------------

def configure_mask_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("video", type=Path)
    p.add_argument("--tracks", type=Path, required=True, help="merged tracks (MOT text)")
    p.add_argument("--id", type=int, required=True, dest="track_id", help="merged track id")
    p.add_argument("--out", type=Path, required=True, help="object folder to write")
    p.add_argument("--samples", type=int, default=MaskOptions.n_samples)
    p.add_argument("--pad", type=float, default=MaskOptions.pad)
    p.add_argument("--refine", choices=REFINE_METHODS, default=MaskOptions.refine)


def run_mask_cli(args: argparse.Namespace) -> int:
    res = sample_and_mask(args.video, args.tracks, args.track_id, args.out,
                          MaskOptions(n_samples=args.samples, pad=args.pad, refine=args.refine))
    print(f"wrote {res.n_images} images to {res.images}, masks to {res.masks}")
    return 0
