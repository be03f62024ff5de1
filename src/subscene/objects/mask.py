"""Sampling and masking (paper §3): one static subscene per merged object.

``subscene mask`` samples N frames uniformly over one object's lifetime (adding frames where
neighbouring views share few features, :mod:`subscene.objects.views`) and writes them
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
from itertools import pairwise
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from subscene.core.atomic import atomic_path
from subscene.core.errors import InputError
from subscene.core.mot import read_mot
from subscene.core.options import add_options, from_args, opt, validate
from subscene.core.video import iter_frames, probe
from subscene.objects.views import (
    Features,
    added_frames,
    sample_frames,
    shared_matches,
    view_features,
)

log = logging.getLogger(__name__)

REFINE_METHODS = ("none", "static", "grabcut")


@dataclass(frozen=True)
class MaskOptions:
    """Options of ``subscene mask``; the workflow's ``mask:`` config passes the same fields."""

    samples: int = opt(40, min=2)
    """frames sampled uniformly over the object's lifetime (the paper used 200)"""
    pad: float = opt(0.1, min=0.0, max=2.0)
    """box padding as a fraction of the box size, so that the object's silhouette survives"""
    refine: str = opt("static", choices=REFINE_METHODS)
    """what to keep inside the padded box: static = drop pixels that match the static
    background (fixed camera; a static occluder in front of the object goes too), grabcut =
    GrabCut seeded by the tracked box, none = the whole box (the paper's subscene)"""
    static_threshold: float = opt(18.0, gt=0.0, max=255.0)
    """static: colour difference (0-255, largest channel) from the background that counts as
    the object"""
    background_samples: int = opt(60, min=3)
    """static: frames spread over the video to learn the background from (fewer for very
    large frames, to bound memory)"""
    adaptive: float = opt(0.5, min=0.0, max=1.0)
    """add views where neighbouring samples share few features: between two samples whose
    verified SIFT matches number under this share of the median over all neighbouring
    samples, the tracked frame in the middle is added (a thin object seen end-on, an object
    behind an occluder); 0: uniform sampling only"""
    jpeg_quality: int = opt(95, min=1, max=100)
    """JPEG quality of the written images"""

    def __post_init__(self) -> None:
        validate(self, "mask")


@dataclass(frozen=True)
class MaskResult:
    images: Path
    masks: Path
    raw: Path
    frames_csv: Path
    occluders: Path
    n_images: int


Box = tuple[int, int, int, int]  # x0, y0, x1, y1 in pixels, x1/y1 exclusive

# Pixels kept around each view for its mask: room for the morphology at the box edge, and for
# GrabCut a ring of background to learn its colour model from.
VIEW_MARGIN = 8
GRABCUT_CONTEXT = 0.25
# The background samples of a 4K video would take gigabytes; fewer (never under 15) keep them
# within this many bytes. 1080p keeps all 60.
BACKGROUND_BUDGET = 400 * 2**20
MIN_BACKGROUND_SAMPLES = 15
# A pixel no box ever uncovers is background when it holds one value (within the threshold)
# in at least this share of the samples: a static occluder in front of the object, or a
# patch of wall the object's box always covers. A turning object's pixel does not.
STABLE_FRACTION = 0.9
# Frames between a view and the two it is compared with for the still test (static_mask).
STILL_GAP = 2
# Those pixels, frame-sized (255: static, yet inside the object's box in every sample).
OCCLUDERS = "occluders.png"


def padded_box(box: np.ndarray, pad: float, width: int, height: int) -> Box:
    left, top, w, h = (float(v) for v in box)
    x0 = int(np.floor(max(0.0, left - pad * w)))
    y0 = int(np.floor(max(0.0, top - pad * h)))
    x1 = int(np.ceil(min(float(width), left + w + pad * w)))
    y1 = int(np.ceil(min(float(height), top + h + pad * h)))
    return x0, y0, x1, y1


def _grow(box: Box, margin: int, width: int, height: int) -> Box:
    x0, y0, x1, y1 = box
    return max(0, x0 - margin), max(0, y0 - margin), min(width, x1 + margin), min(height, y1 + margin)


def _shift(box: Box, origin: tuple[int, int]) -> Box:
    ox, oy = origin
    return box[0] - ox, box[1] - oy, box[2] - ox, box[3] - oy


def box_mask(image: np.ndarray, box: Box, refine: str, inner: np.ndarray) -> np.ndarray:
    """255 inside the kept region, 0 elsewhere (``image`` may be a crop: boxes in its pixels)."""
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


def static_background(samples: dict[int, np.ndarray], tracks: pd.DataFrame, pad: float,
                      region: Box, size: tuple[int, int], threshold: float,
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The static background of ``region`` from frames sampled over the video.

    ``samples`` maps frame -> BGR crop of ``region`` (x0, y0, x1, y1 of a ``size`` = (width,
    height) frame). Where no tracked box covers a pixel in some samples, the background is the
    median of those samples. Where boxes always cover it, it is background only if it barely
    changes over the whole video (see STABLE_FRACTION): a pillar in front of a turning object
    is static and belongs to the background although the object's box always contains it.

    Returns the background (float32, region-sized), where it is known, and where it is known
    only from that steadiness (static occluders, see :func:`static_mask`). With a fixed camera
    this is the second motion system the paper removes: a pixel of an object's box that equals
    this background is not the object.
    """
    frames = sorted(samples)
    width, height = size
    rx0, ry0, rx1, ry1 = region
    rh, rw = ry1 - ry0, rx1 - rx0
    # Boxes per sample in region pixels; the covered masks are drawn per row chunk below (a
    # whole stack of them would take a third of the samples' memory again).
    by_frame = {int(f): g for f, g in tracks.groupby("frame")}
    boxes: list[list[Box]] = []
    for f in frames:
        g = by_frame.get(int(f))
        rows_f = [] if g is None else g[["left", "top", "width", "height"]].to_numpy(float)
        boxes.append([_shift(padded_box(b, pad, width, height), (rx0, ry0)) for b in rows_f])
    background = np.zeros((rh, rw, 3), np.float32)
    known = np.zeros((rh, rw), bool)
    steady_only = np.zeros((rh, rw), bool)
    rows = 32
    with warnings.catch_warnings():
        # All-NaN columns (never uncovered) are expected; the stable test decides them.
        warnings.simplefilter("ignore", RuntimeWarning)
        for y in range(0, rh, rows):
            # Row chunks: memory stays near one copy of the uint8 samples even for 4K frames.
            chunk = np.stack([samples[f][y:y + rows] for f in frames]).astype(np.float32)
            cov = np.zeros(chunk.shape[:3], bool)
            for i, sample_boxes in enumerate(boxes):
                for x0, y0, x1, y1 in sample_boxes:
                    top, bottom = max(y0 - y, 0), max(min(y1, y + rows) - y, 0)
                    cov[i, top:bottom, max(x0, 0):max(x1, 0)] = True
            seen = (~cov).any(axis=0)
            everything = np.median(chunk, axis=0)
            steady = (np.abs(chunk - everything).max(axis=3) <= threshold).mean(axis=0)
            stable = ~seen & (steady >= STABLE_FRACTION)
            chunk[cov] = np.nan
            uncovered = np.nanmedian(chunk, axis=0)
            background[y:y + rows] = np.where(seen[..., None], uncovered,
                                              np.where(stable[..., None], everything, 0))
            known[y:y + rows] = seen | stable
            steady_only[y:y + rows] = stable
    return background, known, steady_only


def static_mask(image: np.ndarray, background: np.ndarray, known: np.ndarray,
                still: np.ndarray, box: Box, threshold: float,
                occluder: np.ndarray | None = None) -> np.ndarray:
    """255 where the padded box holds something other than the static background.

    ``image``, ``background``, ``known``, ``still`` (pixels equal in the frames just before
    and after this one) and ``occluder`` (pixels that are background only because they never
    change, though a box always covers them) cover the same pixels.

    Where the background is unknown (a box always covers the pixel), a still pixel is taken
    for background too: a loose detector box keeps the wall beside a turning object in every
    view, and the object itself moves between frames. Only a still region that the object's
    pixels enclose is kept: a plain-coloured patch of the object moves without changing."""
    h, w = image.shape[:2]
    x0, y0, x1, y1 = box
    diff = np.abs(image.astype(np.float32) - background).max(axis=2)
    # (the background is 0 where it is unknown: there only the still test can tell)
    moving = (known & (diff > threshold)) | (~known & ~still)
    region = np.zeros((h, w), np.uint8)
    region[y0:y1, x0:x1] = np.where(moving[y0:y1, x0:x1], 255, 0)
    region |= _holes(region, ~known & still, box)
    # Texture of the object can match the background by chance: close small holes, then
    # keep a thin margin so SIFT sees the silhouette edge.
    region = cv2.morphologyEx(region, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    region = cv2.morphologyEx(region, cv2.MORPH_CLOSE, np.ones((9, 9), np.uint8))
    region = cv2.dilate(region, np.ones((5, 5), np.uint8))
    out = np.zeros((h, w), np.uint8)
    out[y0:y1, x0:x1] = region[y0:y1, x0:x1]
    if occluder is not None:
        # The margin is for the object's silhouette against the background; grown over a
        # static occluder it would keep the occluder's edge, whose features do not move with
        # the object and mislead SfM.
        out[occluder & (diff <= threshold)] = 0
    return out


def _holes(region: np.ndarray, allowed: np.ndarray, box: Box) -> np.ndarray:
    """255 on the ``allowed`` pixels of the box that ``region`` encloses (not connected to
    the box's edge through pixels outside ``region``)."""
    x0, y0, x1, y1 = box
    inside = region[y0:y1, x0:x1] == 0
    _, labels = cv2.connectedComponents(inside.astype(np.uint8), connectivity=4)
    edge = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    enclosed = inside & ~np.isin(labels, edge)
    out = np.zeros_like(region)
    out[y0:y1, x0:x1] = np.where(enclosed & allowed[y0:y1, x0:x1], 255, 0)
    return out


def still_pixels(frame: np.ndarray, before: np.ndarray | None, after: np.ndarray | None,
                 threshold: float) -> np.ndarray:
    """Pixels of ``frame`` within ``threshold`` of the frames around it (all of those given)."""
    still = np.ones(frame.shape[:2], bool)
    for other in (before, after):
        if other is not None:
            still &= np.abs(frame.astype(np.int16) - other).max(axis=2) <= threshold
    return still


@dataclass
class _View:
    frame: int
    tracked: np.ndarray  # left, top, width, height
    box: Box  # padded, in frame pixels
    crop_box: Box  # what is kept of the frame
    crop: np.ndarray | None = None
    before: np.ndarray | None = None  # the crop STILL_GAP frames earlier, until ...
    still: np.ndarray | None = None  # ... the one as many later gives still_pixels


def _union(boxes: list[Box]) -> Box:
    a = np.asarray(boxes)
    return int(a[:, 0].min()), int(a[:, 1].min()), int(a[:, 2].max()), int(a[:, 3].max())


def _plan_view(frame: int, by_frame: pd.DataFrame, options: MaskOptions, width: int,
               height: int) -> _View:
    tracked = by_frame.loc[frame, ["left", "top", "width", "height"]].to_numpy(float)
    box = padded_box(tracked, options.pad, width, height)
    margin = VIEW_MARGIN
    if options.refine == "grabcut":
        margin = max(VIEW_MARGIN, int(GRABCUT_CONTEXT * max(box[2] - box[0], box[3] - box[1])))
    return _View(frame, tracked, box, _grow(box, margin, width, height))


def _decode(video: str | Path, views: dict[int, _View], raw: Path, params: list[int],
            static: bool, threshold: float, background: tuple[Box, int, int] | None
            ) -> dict[int, np.ndarray]:
    """One pass over ``video``: each view's crop (its frame written to ``raw``), with the
    static refinement its still pixels, and, given ``background`` = (region, step, most),
    crops of the region every step frames -> {frame: crop}."""
    samples: dict[int, np.ndarray] = {}
    step = background[1] if background else 0
    last = max(views) + (STILL_GAP if static else 0)
    recent: dict[int, np.ndarray] = {}  # the last STILL_GAP frames, for the still test
    for idx, frame in iter_frames(video):
        if static:
            recent[idx] = frame
            recent.pop(idx - STILL_GAP - 1, None)
            earlier = views.get(idx - STILL_GAP)
            if earlier is not None and earlier.crop is not None:
                x0, y0, x1, y1 = earlier.crop_box
                earlier.still = still_pixels(earlier.crop, earlier.before,
                                             frame[y0:y1, x0:x1], threshold)
                earlier.before = None
        view = views.get(idx)
        if view is not None and static and idx - STILL_GAP in recent:
            x0, y0, x1, y1 = view.crop_box
            view.before = recent[idx - STILL_GAP][y0:y1, x0:x1].copy()
        if view is not None:
            name = f"{idx:06d}.jpg"
            if not cv2.imwrite(str(raw / name), frame, params):
                raise InputError(f"could not write {raw.parent.name}/raw/{name}")
            cx0, cy0, cx1, cy1 = view.crop_box
            view.crop = frame[cy0:cy1, cx0:cx1].copy()
        if background is not None:
            (rx0, ry0, rx1, ry1), _, most = background
            if (idx - 1) % step == 0:
                samples[idx] = frame[ry0:ry1, rx0:rx1].copy()
                if len(samples) >= 2 * most:
                    # The video is longer than its header said: thin the samples out evenly.
                    step *= 2
                    samples = {f: s for f, s in samples.items() if (f - 1) % step == 0}
        elif idx >= last:
            break
    return samples


def _check_decoded(views: dict[int, _View], merged: str | Path, track_id: int,
                   video: str | Path) -> None:
    lost = sorted(f for f, v in views.items() if v.crop is None)
    if lost:
        raise InputError(f"{merged}: id {track_id} is tracked on frames {lost[:5]} but "
                         f"{video} has no such frames; were the tracks made from another video?")


@dataclass
class _Background:
    """The static refinement's model of the region the object's boxes span."""

    region: Box
    image: np.ndarray
    known: np.ndarray
    occluder: np.ndarray


def _mask_view(view: _View, options: MaskOptions, bg: _Background | None, width: int,
               height: int) -> tuple[np.ndarray, np.ndarray]:
    """(mask, masked image), frame-sized, of one decoded view."""
    crop = view.crop
    assert crop is not None
    cx0, cy0, cx1, cy1 = view.crop_box
    box = _shift(view.box, (cx0, cy0))
    if bg is not None:
        rx0, ry0 = bg.region[:2]
        sub = (slice(cy0 - ry0, cy1 - ry0), slice(cx0 - rx0, cx1 - rx0))
        if view.still is None:  # the video ends within STILL_GAP frames of it
            view.still = still_pixels(crop, view.before, None, options.static_threshold)
        local = static_mask(crop, bg.image[sub], bg.known[sub], view.still, box,
                            options.static_threshold, bg.occluder[sub])
    else:
        inner = view.tracked - np.array([cx0, cy0, 0, 0], float)
        local = box_mask(crop, box, options.refine, inner)
    mask = np.zeros((height, width), np.uint8)
    mask[cy0:cy1, cx0:cx1] = local
    masked = np.zeros((height, width, 3), np.uint8)
    masked[cy0:cy1, cx0:cx1] = np.where(local[..., None] > 0, crop, 0)
    view.crop = view.before = view.still = None
    return mask, masked


def _write_views(views: list[_View], tmp: Path, out: Path, options: MaskOptions,
                 bg: _Background | None, size: tuple[int, int], params: list[int], added: bool,
                 features: dict[int, Features] | None) -> list[dict]:
    """Mask and write ``views`` -> their frames.csv rows (``params``: the JPEG settings);
    with ``features``, the SIFT features of each masked view go there (to find the gaps of
    :func:`added_frames`)."""
    records = []
    for i, view in enumerate(views):
        mask, masked = _mask_view(view, options, bg, *size)
        if features is not None:
            features[view.frame] = view_features(masked, mask)
        name = f"{view.frame:06d}.jpg"
        if not cv2.imwrite(str(tmp / "images" / name), masked, params):
            raise InputError(f"could not write {out / 'images' / name}")
        cv2.imwrite(str(tmp / "masks" / f"{name}.png"), mask)
        records.append({"frame": view.frame, "image": name, "left": view.box[0],
                        "top": view.box[1], "width": view.box[2] - view.box[0],
                        "height": view.box[3] - view.box[1], "added": int(added)})
        if (i + 1) % 50 == 0:
            log.info("  %d/%d frames written", i + 1, len(views))
    return records


def _background_samples(region: tuple[int, int, int, int], options: MaskOptions) -> int:
    """How many background crops of ``region`` the static refinement keeps in memory."""
    rx0, ry0, rx1, ry1 = region
    per_sample = (rx1 - rx0) * (ry1 - ry0) * 3
    return int(np.clip(BACKGROUND_BUDGET // max(per_sample, 1), MIN_BACKGROUND_SAMPLES,
                       options.background_samples))


def _frames_to_add(order: list[int], tracked: np.ndarray, features: dict[int, Features],
                   adaptive: float) -> list[int]:
    """Tracked frames to add between neighbouring views that share few verified matches."""
    matches = [shared_matches(features[a], features[b]) for a, b in pairwise(order)]
    extra = added_frames(order, tracked, matches, adaptive)
    log.info("neighbouring views share %s verified matches (median %.0f); %s",
             f"{min(matches)}-{max(matches)}" if matches else "no",
             float(np.median(matches)) if matches else 0.0,
             f"adding {len(extra)} frames where they share under "
             f"{adaptive:g} of it: {extra}" if extra else "no frames added")
    return extra


def sample_and_mask(video: str | Path, merged: str | Path, track_id: int, out: str | Path,
                    options: MaskOptions) -> MaskResult:
    """Write ``images/``, ``masks/``, ``raw/`` and ``frames.csv`` for one merged track.

    One pass over the video, holding only crops: each sampled view's box (written to ``raw/``
    as soon as it is decoded) and, for the static refinement, background samples of the
    region the object's boxes span; a second pass decodes the frames added where neighbouring
    views share few features (``options.adaptive``, :mod:`subscene.objects.views`). Memory
    does not grow with the length of the video.
    """
    out = Path(out)
    tracks = read_mot(merged)
    rows = tracks[tracks["id"] == int(track_id)].drop_duplicates("frame")
    if rows.empty:
        known_ids = sorted(tracks["id"].unique().tolist())
        raise InputError(f"{merged}: no track with id {track_id} (ids present: {known_ids[:20]})")
    # The header's frame count only spreads the background samples; every frame number used
    # comes from decoding (phone files often claim a frame more than they hold).
    info = probe(video, exact=False)
    W, H = info.width, info.height
    tracked = rows["frame"].to_numpy()
    frames = sample_frames(tracked, options.samples)
    log.info("%s id %d: sampling %d of %d frames", video, track_id, len(frames), len(rows))
    by_frame = rows.set_index("frame")
    # Every tracked frame is planned: an added view can be any of them, and the background
    # region spans all their boxes so that an added view lies inside it too.
    planned = {int(f): _plan_view(int(f), by_frame, options, W, H) for f in tracked}
    views = {int(f): planned[int(f)] for f in frames}
    static = options.refine == "static"
    region = _union([v.crop_box for v in planned.values()])
    rx0, ry0, rx1, ry1 = region
    bg_max = _background_samples(region, options) if static else options.background_samples
    step = max(1, -(-info.n_frames // bg_max))
    params = [cv2.IMWRITE_JPEG_QUALITY, options.jpeg_quality]
    with atomic_path(out) as tmp:
        for sub in ("images", "masks", "raw"):
            (tmp / sub).mkdir(parents=True)
        samples = _decode(video, views, tmp / "raw", params, static, options.static_threshold,
                          (region, step, bg_max) if static else None)
        _check_decoded(views, merged, track_id, video)
        bg = None
        if static:
            keep = sample_frames(np.array(sorted(samples)), bg_max)
            samples = {int(f): samples[int(f)] for f in keep}
            log.info("estimating the static background from %d frames", len(samples))
            # Tight boxes: the padding is mostly background, and its pixels must be learnt.
            bg = _Background(region, *static_background(
                samples, tracks, 0.0, region, (W, H), options.static_threshold))
            del samples
        features: dict[int, Features] | None = {} if options.adaptive > 0 else None
        records = _write_views([views[f] for f in sorted(views)], tmp, out, options, bg, (W, H),
                               params, False, features)
        if features is not None:
            extra = _frames_to_add(sorted(views), tracked, features, options.adaptive)
            if extra:
                more = {f: planned[f] for f in extra}
                _decode(video, more, tmp / "raw", params, static, options.static_threshold, None)
                _check_decoded(more, merged, track_id, video)
                records += _write_views([more[f] for f in extra], tmp, out, options, bg, (W, H),
                                        params, True, None)
        records.sort(key=lambda r: r["frame"])
        pd.DataFrame(records).to_csv(tmp / "frames.csv", index=False)
        # Densification's outline check must not count a view in which a static occluder
        # hides the object as one that sees background there (the multi scene's pillar).
        occluders = np.zeros((H, W), np.uint8)
        if bg is not None:
            occluders[ry0:ry1, rx0:rx1] = np.where(bg.occluder, 255, 0)
        if not cv2.imwrite(str(tmp / OCCLUDERS), occluders):
            raise InputError(f"could not write {out / OCCLUDERS}")
    return MaskResult(images=out / "images", masks=out / "masks", raw=out / "raw",
                      frames_csv=out / "frames.csv", occluders=out / OCCLUDERS,
                      n_images=len(records))


# --- CLI -------------------------------------------------------------------------------------

def configure_mask_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("video", type=Path, help="video file or folder of images")
    p.add_argument("--tracks", type=Path, required=True, help="merged tracks (MOT text)")
    p.add_argument("--id", type=int, required=True, dest="track_id", help="merged track id")
    p.add_argument("--out", type=Path, required=True, help="object folder to write")
    add_options(p, MaskOptions)


def run_mask_cli(args: argparse.Namespace) -> int:
    res = sample_and_mask(args.video, args.tracks, args.track_id, args.out,
                          from_args(MaskOptions, args))
    print(f"wrote {res.n_images} images to {res.images}, masks to {res.masks}")
    return 0
