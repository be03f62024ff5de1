"""The incremental pass loop: the passes it leaves out are those that repeat the one before,
and its models are COLMAP's own."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import pycolmap
import pytest

from subscene.core.video import iter_frames
from subscene.reconstruction.incremental import incremental_passes
from subscene.reconstruction.options import ReconstructOptions
from subscene.reconstruction.sfm.features import extract_features, match_features
from subscene.reconstruction.sfm.settings import colmap_settings
from subscene.synth import SynthOptions, generate


@pytest.fixture(scope="module")
def raw_turntable(tmp_path_factory) -> tuple[Path, Path]:
    """Matched database of the untouched frames of a fixed-camera turntable video: the static
    room gives every pair a hundred or more verified inliers and no parallax, which is what
    makes raw mappings hopeless and slow."""
    tmp = tmp_path_factory.mktemp("raw")
    files = generate("uncontrolled", tmp / "scene", SynthOptions(frames=16, width=320, height=240))
    images = tmp / "raw"
    images.mkdir()
    for f, img in iter_frames(files.video):
        cv2.imwrite(str(images / f"{f:06d}.jpg"), img)
    names = sorted(p.name for p in images.iterdir())
    settings = colmap_settings(ReconstructOptions(threads=1, dense="none"), None, None)
    db = tmp / "database.db"
    extract_features(db, images, names, settings, single_camera=True)
    match_features(db, "exhaustive", settings)
    return db, images


def _models(models: dict) -> list[tuple[int, int]]:
    return sorted(((m.num_reg_images(), m.num_points3D()) for m in models.values()), reverse=True)


def _options(min_inliers: int):
    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads = 1
    options.mapper.init_min_num_inliers = min_inliers
    return options


@pytest.mark.parametrize("min_inliers, skipped", [(100, ["min 25 inliers"]), (400, [])])
def test_passes_match_colmap_and_only_repeats_are_skipped(raw_turntable, tmp_path, caplog,
                                                          min_inliers, skipped):
    db, images = raw_turntable
    pycolmap.set_random_seed(0)
    theirs = _models(pycolmap.incremental_mapping(db, images, tmp_path / "colmap",
                                                  options=_options(min_inliers)))
    pycolmap.set_random_seed(0)
    with caplog.at_level(logging.INFO, logger="subscene.reconstruction.incremental"):
        ours = _models(incremental_passes(db, images, _options(min_inliers)))
    assert ours == theirs and ours[0][0] >= 2
    lines = [r.getMessage() for r in caplog.records]
    assert [m for m in lines if "skipped" in m] == [f"mapping pass at {s} skipped: no pair has "
                                                   f"{int(s.split()[1])} to "
                                                   f"{4 * int(s.split()[1]) - 1} verified "
                                                   "inliers, so it would repeat the pass before"
                                                   for s in skipped]
    # at 400 the halved thresholds (200, 100) let pairs in that the pass before could not
    # use, so all four relaxed passes run, as in COLMAP
    assert sum("mapping pass relaxed" in m for m in lines) == 4 - len(skipped)
