"""SIFT extraction and matching with pycolmap: matching runs in a child process and again
with another RANSAC seed when pycolmap crashes there, and a sample of the exhaustive pairs is
matched first to tell a frame set whose matches stand still (see stationary.py)."""

from __future__ import annotations

import logging
import shutil
import time
from pathlib import Path

from subscene.reconstruction.isolate import ChildCrashed, run_forked
from subscene.reconstruction.sfm.settings import ColmapSettings, device
from subscene.reconstruction.stationary import sample_pairs, stationary_share

logger = logging.getLogger(__name__)


def extract_features(db: Path, images: Path, names: list[str], settings: ColmapSettings,
             single_camera: bool) -> None:
    import pycolmap

    mode = pycolmap.CameraMode.SINGLE if single_camera else pycolmap.CameraMode.AUTO
    # Image ids are given in the order images enter the database; extraction threads finish
    # in any order, so import the images first (one thread, name order): same ids, same
    # matching and mapping order, the same model on a rerun.
    pycolmap.Database.open(db).close()
    pycolmap.import_images(db, images, mode, names, settings.reader)
    pycolmap.extract_features(db, images, image_names=names, camera_mode=mode,
                              reader_options=settings.reader,
                              extraction_options=settings.extraction, device=device())


def match_features(db: Path, matcher: str, settings: ColmapSettings, pairs: Path | None = None) -> None:
    """Match ``db`` by ``matcher``, or only the image pairs listed in ``pairs`` (one
    "name1 name2" per line; a later matching skips the pairs already matched)."""
    import pycolmap

    if pairs is not None:
        pycolmap.match_image_pairs(
            db, matching_options=settings.matching,
            pairing_options=pycolmap.ImportedPairingOptions(match_list_path=str(pairs)),
            verification_options=settings.verification, device=device())
    elif matcher == "exhaustive":
        pycolmap.match_exhaustive(db, matching_options=settings.matching,
                                  pairing_options=settings.exhaustive,
                                  verification_options=settings.verification, device=device())
    else:
        pycolmap.match_sequential(db, matching_options=settings.matching,
                                  pairing_options=settings.sequential,
                                  verification_options=settings.verification, device=device())


# RANSAC seeds tried when pycolmap crashes while verifying matches (see isolate.py)
MATCH_TRIES = 3


def match_guarded(db: Path, matcher: str, settings: ColmapSettings, pairs: Path | None = None
                   ) -> None:
    """Match in a child process; when pycolmap crashes there, match again from the
    unmatched features with the next RANSAC seed (the crash depends on the sample drawn)."""
    unmatched = db.with_name(db.name + ".unmatched")
    shutil.copyfile(db, unmatched)
    ransac = settings.verification.ransac
    seed = ransac.random_seed
    try:
        for attempt in range(MATCH_TRIES):
            ransac.random_seed = seed + attempt
            try:
                run_forked("pycolmap matching", match_features, db, matcher, settings, pairs)
                return
            except ChildCrashed as exc:
                if exc.signal_name is None or attempt == MATCH_TRIES - 1:
                    raise
                logger.warning("%s with RANSAC seed %d; matching again with seed %d", exc,
                               ransac.random_seed, ransac.random_seed + 1)
                shutil.copyfile(unmatched, db)
    finally:
        ransac.random_seed = seed
        unmatched.unlink(missing_ok=True)


class Stationary(Exception):
    """The frame set's verified matches mostly stand still (see stationary.py)."""

    def __init__(self, share: float, pairs: int | None = None) -> None:
        super().__init__(share)
        self.share, self.pairs = share, pairs

    def reason(self) -> str:
        where = "" if self.pairs is None else f" of {self.pairs} sampled image pairs"
        return (f"{100 * self.share:.0f} % of the verified matches{where} stand still between "
                "their images: the camera did not move relative to most of what it saw (a fixed "
                "camera, a static background and a moving object), which SfM cannot map; "
                "reconstruct the object's cut-out views (the masked variants), or give "
                "--filter-stationary, or --max-stationary 1 to map anyway")


def stationary_or_raise(db: Path, settings: ColmapSettings, max_stationary: float,
                         sampled: int | None = None) -> float | None:
    """The share of ``db``'s verified matches that stand still; raise Stationary above
    ``max_stationary`` (``sampled``: how many pairs ``db`` holds, when it is a sample)."""
    still = stationary_share(db, settings.verification.stationary_matches_max_error)
    if still is not None and still > max_stationary:
        raise Stationary(still, sampled)
    return still


# image pairs matched first to tell a stationary set before matching all of its pairs
PROBE_PAIRS = 40


def probe_stationary(db: Path, names: list[str], settings: ColmapSettings, max_stationary: float,
                      seconds: dict[str, float]) -> None:
    """Match a sample of the exhaustive pairs and raise Stationary when their matches already
    stand still beyond ``max_stationary``: a raw turntable set then skips the rest of its
    matching (the demo's 780-1 275 raw pairs against 40). The pairs stay matched."""
    t = time.perf_counter()
    sample = sample_pairs(names, PROBE_PAIRS, settings.verification.ransac.random_seed)
    listing = db.with_name("probe_pairs.txt")
    listing.write_text("".join(f"{a} {b}\n" for a, b in sample))
    match_guarded(db, "exhaustive", settings, listing)
    try:
        stationary_or_raise(db, settings, max_stationary, len(sample))
    finally:
        seconds["probe"] = round(time.perf_counter() - t, 3)
