"""Where a model's points land against the object's outline in cut-out views.

A cut-out view shows the object on black (and a static occluder in front of it black too).
:class:`CutoutOptions` says how such a view tells the object from its background; the
keypoints at the cut (keypoints.py), the mapping judge's :func:`outline_check` and CPU
stereo's carving all read the views through it.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from subscene.core.colmap_io import project_points
from subscene.core.errors import InputError
from subscene.core.threads import thread_count
from subscene.reconstruction.views import View, model_views


@dataclass(frozen=True)
class CutoutOptions:
    """How a cut-out view's pixels are read, shared by CPU stereo, the outline check that
    judges a model and the keypoints at the cut. Built only by
    :meth:`~subscene.reconstruction.options.DensifyOptions.cutout`: the options (defaults,
    help, --dense-* flags) are declared there, once."""

    black_threshold: int
    mask_erode_px: int
    occluder_margin_px: int
    carve_margin_px: int
    max_image_size: int
    threads: int


class ViewImages:
    """Each view's image at stereo resolution and its valid-pixel mask, read once."""

    def __init__(self, images: Path, masks: Path | None, opts: CutoutOptions,
                 occluders: Path | None = None) -> None:
        self.images, self.masks, self.opts = images, masks, opts
        self._cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._carved: dict[str, np.ndarray] = {}
        self._lock = threading.Lock()  # stereo pairs run on several threads
        self._occluders: np.ndarray | None = None
        if occluders is not None:
            occ = cv2.imread(str(occluders), cv2.IMREAD_GRAYSCALE)
            if occ is None:
                raise InputError(f"cannot read the occluder image {occluders}; it is written "
                                 "by `subscene mask` next to images/ (mask it again)")
            self._occluders = occ > 0

    def get(self, view: View) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            hit = self._cache.get(view.name)
        if hit is None:
            # decoded outside the lock, so that pairs of other images need not wait; two
            # threads loading one image get the same arrays and keep the first
            img = _load(self.images / view.name, view)
            valid = _valid_mask(img, self._mask(view), view, self.opts)
            margin = self.opts.occluder_margin_px
            if self._occluders is not None and margin > 0:
                near = cv2.dilate(self._occluders_at(view).astype(np.uint8),
                                  np.ones((2 * margin + 1, 2 * margin + 1), np.uint8))
                valid[near > 0] = 0
            loaded = (img, valid)
            with self._lock:
                hit = self._cache.setdefault(view.name, loaded)
        return hit

    def outline(self, view: View) -> np.ndarray:
        """Pixels that may hold the object: not black, inside the COLMAP mask, widened by
        ``carve_margin_px`` (no erosion: this bounds points, it does not feed SGBM)."""
        img = self.get(view)[0]
        loose = replace(self.opts, mask_erode_px=0)
        valid = _valid_mask(img, self._mask(view), view, loose)
        if self.opts.carve_margin_px > 0:
            k = 2 * self.opts.carve_margin_px + 1
            valid = cv2.dilate(valid, np.ones((k, k), np.uint8))
        return valid > 0

    def carved(self, view: View) -> np.ndarray:
        """Pixels that show background: outside the outline and not hidden by an occluder.
        Kept per view: :func:`outline_check` asks for each view twice."""
        with self._lock:
            hit = self._carved.get(view.name)
        if hit is not None:
            return hit
        outline = self.outline(view)
        if self._occluders is None:
            background = ~outline
        else:
            background = ~outline & ~occluded(outline, self._occluders_at(view))
        with self._lock:
            return self._carved.setdefault(view.name, background)

    def _occluders_at(self, view: View) -> np.ndarray:
        """The occluder pixels at the view's stereo resolution."""
        assert self._occluders is not None
        occ = self._occluders
        if occ.shape[::-1] != view.size:
            occ = cv2.resize(occ.astype(np.uint8), view.size,
                             interpolation=cv2.INTER_NEAREST) > 0
        return occ

    def _mask(self, view: View) -> Path | None:
        return self.masks / f"{view.name}.png" if self.masks is not None else None


def occluded(outline: np.ndarray, occluders: np.ndarray) -> np.ndarray:
    """Occluder pixels lying between the object's pixels of their row or of their column.

    ``occluders`` marks the static pixels the object's box always covers: a pillar in front
    of the object, but also plain background next to it. Only where the object shows on
    both sides of such a pixel can it be hiding the object; beside the object it is the
    background that carving must see (stereo's flaps past the silhouette land there).
    """
    def between(axis: int) -> np.ndarray:
        n = outline.shape[axis]
        idx = np.arange(n).reshape((-1, 1) if axis == 0 else (1, -1))
        first = np.where(outline.any(axis=axis, keepdims=True),
                         np.argmax(outline, axis=axis, keepdims=True), n)
        last = n - 1 - np.argmax(np.flip(outline, axis=axis), axis=axis, keepdims=True)
        return (idx > first) & (idx < last)

    return occluders & ~outline & (between(1) | between(0))


def _load(path: Path, view: View) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"cannot read image {path} for densification")
    if view.scale < 1.0:
        img = cv2.resize(img, view.size, interpolation=cv2.INTER_AREA)
    return img


def _valid_mask(img: np.ndarray, mask_path: Path | None, view: View,
                opts: CutoutOptions) -> np.ndarray:
    valid = img.max(axis=2) > opts.black_threshold
    if mask_path is not None and mask_path.is_file():
        m = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
        if m is not None:
            if m.shape[::-1] != view.size:
                m = cv2.resize(m, view.size, interpolation=cv2.INTER_NEAREST)
            valid &= m > 0
    valid = valid.astype(np.uint8)
    if opts.mask_erode_px > 0:
        k = 2 * opts.mask_erode_px + 1
        valid = cv2.erode(valid, np.ones((k, k), np.uint8))
    return valid


def missed_by_view(xyz: np.ndarray, views: list[View], images: ViewImages, threads: int
                   ) -> list[tuple[np.ndarray, int]]:
    """For each view, the indices of the points that land on background in it, and how many
    points land in its frame in front of it."""
    def missed(v: View) -> tuple[np.ndarray, int]:
        background = images.carved(v)
        uv, z = project_points(xyz, v.R, v.t, v.K, v.dist)
        H, W = background.shape
        with np.errstate(invalid="ignore"):
            u = np.rint(uv[:, 0])
            w = np.rint(uv[:, 1])
            idx = np.flatnonzero((z > 1e-9) & (u >= 0) & (u < W) & (w >= 0) & (w < H))
        return idx[background[w[idx].astype(np.int64), u[idx].astype(np.int64)]], len(idx)

    # numpy lets go of the GIL on these whole-array steps, so views run on threads
    with ThreadPoolExecutor(thread_count(threads)) as pool:
        return list(pool.map(missed, views))


def count_misses(n_points: int, missed: list[tuple[np.ndarray, int]]) -> np.ndarray:
    """For each point, the number of views in which it lands on background."""
    misses = np.zeros(n_points, np.int32)
    for idx, _ in missed:
        misses[idx] += 1
    return misses


def outline_misses(xyz: np.ndarray, views: list[View], images: ViewImages, threads: int
                   ) -> np.ndarray:
    """For each point, the number of views in which it lands on background."""
    return count_misses(len(xyz), missed_by_view(xyz, views, images, threads))


# Views are cut out when background fills at least this share of the median one: the demo's
# masked views 74-97 %, controlled videos (black backdrop) 52-85 %, raw frames 0.5-2 % (the
# black turntable: no outline to check against).
MIN_BACKGROUND_SHARE = 0.25


@dataclass(frozen=True)
class OutlineCheck:
    """Where a model's sparse points land on background (outside the object's outline, not
    behind an occluder) in its registered views."""

    outside: float
    """share of the points that land on background in at least one view"""
    view_shares: dict[int, float]
    """image id -> share of the points in front of that view and in its frame that land on
    background there"""
    outside_often: float = 0.0
    """share of the points that land on background in at least :func:`often_views` views"""


# A point of a correct model lands on background in a view now and then (pose error at the
# outline, a box cut short, the edge of an occluder): the demo's multi truck, 40 % behind a
# pillar, puts 24-31 % of its sparse points there in at least one view and 18-25 % in two,
# but 1-8 % in five (the other demo models 0-3 % in five). A model with wrong cameras puts
# its points on background in every view it got wrong: GLOMAP's wrong multi truck model 48 %
# in five. Five views is a quarter of 20: fewer than a quarter of the views registered wrong
# are taken out one by one (reconstruct's view drop), more make the model wrong.
OFTEN_VIEWS = 5


def often_views(n_views: int) -> int:
    """In how many views a point must land on background to count in ``outside_often``:
    ``OFTEN_VIEWS``, or a quarter of the views of a smaller model (at least 2)."""
    return max(2, min(OFTEN_VIEWS, n_views // 4))


def outline_check(rec, images: Path, masks: Path | None = None,
                  cutout: CutoutOptions | None = None, occluders: Path | None = None
                  ) -> OutlineCheck | None:
    """The model's outline check; None when it has no points or the views are not cut out
    (background under ``MIN_BACKGROUND_SHARE`` of the median view).

    Every point of the object projects inside its silhouette in every view, whichever side
    faces the camera, so a correct model keeps ``outside`` near zero; one whose cameras are
    wrong (GLOMAP collapsed into a mirrored or folded solution) puts its points on background
    in the views it got wrong, and a single view registered with a wrong pose puts much of the
    object on background in its own image (the multi demo's truck: 0.56 for two views 33-36
    degrees off, at most 0.09 for the others). Cheap: the sparse points, one image read per
    view.
    """
    if cutout is None:
        # imported here: the options module imports this one for CutoutOptions
        from subscene.reconstruction.options import DensifyOptions

        cutout = DensifyOptions().cutout()
    opts = cutout
    xyz = np.array([p.xyz for p in rec.points3D.values()], dtype=np.float64).reshape(-1, 3)
    if len(xyz) == 0:
        return None
    views = model_views(rec, opts.max_image_size)
    source = ViewImages(images, masks, opts, occluders)
    if float(np.median([source.carved(v).mean() for v in views])) < MIN_BACKGROUND_SHARE:
        return None
    missed = missed_by_view(xyz, views, source, opts.threads)
    misses = count_misses(len(xyz), missed)
    return OutlineCheck(
        outside=float((misses >= 1).mean()),
        view_shares={v.image_id: len(idx) / max(n, 1)
                     for v, (idx, n) in zip(views, missed, strict=True)},
        outside_often=float((misses >= often_views(len(views))).mean()))
