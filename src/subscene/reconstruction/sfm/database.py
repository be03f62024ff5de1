"""The matched feature database of one run: extracted and matched here, or copied from a
cache that the runs on one frame set share (``--database``: matched, ``--features``: SIFT
features before masking), each guarded by a lock and keyed by everything it depends on."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import logging
import shutil
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

from subscene.core.atomic import atomic_path
from subscene.reconstruction.keypoints import apply_masks
from subscene.reconstruction.sfm.features import (
    extract_features,
    match_guarded,
    probe_stationary,
)
from subscene.reconstruction.sfm.settings import ColmapSettings

logger = logging.getLogger(__name__)


class PhaseError(Exception):
    """pycolmap failed in ``phase`` (the cause is the pycolmap exception)."""

    def __init__(self, phase: str) -> None:
        super().__init__(phase)
        self.phase = phase


def extract_and_match(db: Path, images: Path, names: list[str], settings: ColmapSettings,
                       matcher: str, single_camera: bool, seconds: dict[str, float],
                       features: Path | None = None, masks: Path | None = None,
                       max_stationary: float = 1.0) -> str:
    """Extract (or take the shared ``features``) and match into ``db`` -> how the features
    came: "own", or "built" / "reused" (the shared ones). Raises Stationary when a sample
    of the exhaustive pairs stands still beyond ``max_stationary``."""
    t = time.perf_counter()
    logger.info("extracting SIFT features from %d images", len(names))
    try:
        if features is None:
            extract_features(db, images, names, settings, single_camera)
            how = "own"
        else:
            how = shared_features(db, features, images, names, settings, single_camera, masks)
    except (RuntimeError, ValueError) as exc:
        raise PhaseError("extract") from exc
    seconds["extract"] = round(time.perf_counter() - t, 3)
    t = time.perf_counter()
    logger.info("%s matching (%.1f s extraction)", matcher, seconds["extract"])
    try:
        # COLMAP's pair list is split at spaces: names with one get the check after matching
        if (matcher == "exhaustive" and max_stationary < 1.0
                and not any(" " in name for name in names)):
            probe_stationary(db, names, settings, max_stationary, seconds)
        match_guarded(db, matcher, settings)
    except (RuntimeError, ValueError) as exc:
        raise PhaseError("match") from exc
    seconds["match"] = round(time.perf_counter() - t, 3)
    return how


def hash_images(images: Path, names: list[str], masks: Path | None = None) -> Any:
    """A sha256 fed with each image's name and bytes (and its mask's bytes)."""
    h = hashlib.sha256()
    for name in names:
        h.update(name.encode() + b"\0" + (images / name).read_bytes())
        if masks is not None:
            h.update((masks / f"{name}.png").read_bytes())
    return h


@contextlib.contextmanager
def keyed_cache(path: Path, key: str) -> Iterator[bool]:
    """Hold the lock of the file cache ``path`` -> whether it was made from ``key``'s inputs.

    A job that finds it stale writes ``path`` (atomically) inside the block; leaving the block
    without an error then records ``key`` beside it. Two jobs of one cache run one at a time,
    so the second reuses what the first wrote.
    """
    key_file = path.with_name(path.name + ".key")
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(path.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        fresh = path.is_file() and key_file.is_file() and key_file.read_text().strip() == key
        yield fresh
        if not fresh:
            with atomic_path(key_file) as tmp:
                tmp.write_text(key + "\n")


def features_key(images: Path, names: list[str], settings: ColmapSettings,
                  single_camera: bool) -> str:
    """What unmasked SIFT features depend on: the image bytes, the reader (its mask folder
    aside) and extraction settings (threads aside), and pycolmap."""
    import pycolmap

    h = hash_images(images, names)
    used = [settings.reader, settings.extraction]
    h.update(json.dumps([single_camera, pycolmap.__version__,
                         *(plain_settings(o.todict()) for o in used)], sort_keys=True).encode())
    return h.hexdigest()


def shared_features(db: Path, features: Path, images: Path, names: list[str],
                     settings: ColmapSettings, single_camera: bool, masks: Path | None) -> str:
    """Copy the unmasked features of ``features`` to ``db`` (extracting them there first when
    they were made from other inputs), then keep only the keypoints inside ``masks``.
    Returns "reused" or "built"."""
    key = features_key(images, names, settings, single_camera)
    with keyed_cache(features, key) as fresh:
        if not fresh:
            unmasked = replace(settings, reader=without_masks(settings.reader))
            with atomic_path(features) as tmp:
                extract_features(tmp, images, names, unmasked, single_camera)
        shutil.copyfile(features, db)
    how = "reused" if fresh else "built"
    if masks is not None:
        kept, total = apply_masks(db, masks)
        logger.info("%s features: %d of %d keypoints lie inside the masks", how, kept, total)
    return how


def without_masks(reader: Any) -> Any:
    import pycolmap

    # Field by field: a path that was never set reads back as ".", and given back it would
    # name a mask file COLMAP looks for.
    copy = pycolmap.ImageReaderOptions()
    for key, value in reader.todict().items():
        if key != "mask_path" and not (isinstance(value, Path) and str(value) == "."):
            setattr(copy, key, value)
    return copy


def plain_settings(obj: Any) -> Any:
    """Settings as plain JSON, without those the result does not depend on."""
    if isinstance(obj, dict):
        return {k: plain_settings(v) for k, v in obj.items()
                if k not in ("num_threads", "mask_path", "gpu_index")}
    return str(obj)


def database_key(images: Path, names: list[str], masks: Path | None, settings: ColmapSettings,
                  matcher: str, single_camera: bool) -> str:
    """What the matched database depends on: image and mask bytes, every extraction and
    matching setting (threads aside: the result does not depend on them) and pycolmap."""
    import pycolmap

    h = hash_images(images, names, masks)

    used = [settings.reader, settings.extraction, settings.matching, settings.verification,
            settings.exhaustive if matcher == "exhaustive" else settings.sequential]
    h.update(json.dumps([matcher, single_camera, masks is not None, pycolmap.__version__,
                         *(plain_settings(o.todict()) for o in used)], sort_keys=True).encode())
    return h.hexdigest()


def shared_database(db: Path, shared: Path, images: Path, names: list[str],
                     settings: ColmapSettings, matcher: str, single_camera: bool,
                     masks: Path | None, seconds: dict[str, float],
                     features: Path | None = None, max_stationary: float = 1.0
                     ) -> tuple[str, str | None]:
    """Copy ``shared`` to ``db`` when it was made from the same inputs, else build it there.

    The runs of one frame set (incremental and global engine) match the same features; a
    lock makes a second run wait for the first instead of extracting and matching again.
    Returns "reused" or "built", and how the features came when it was built (see
    :func:`extract_and_match`).
    """
    key = database_key(images, names, masks, settings, matcher, single_camera)
    with keyed_cache(shared, key) as fresh:
        if fresh:
            t = time.perf_counter()
            shutil.copyfile(shared, db)
            seconds["copy_database"] = round(time.perf_counter() - t, 3)
            logger.info("reusing the matched database %s", shared)
            return "reused", None
        how = extract_and_match(db, images, names, settings, matcher, single_camera, seconds,
                                 features, masks, max_stationary)
        with atomic_path(shared) as tmp:
            shutil.copyfile(db, tmp)
        return "built", how
