"""COLMAP's incremental mapping, driven pass by pass so that no pass repeats the one before.

COLMAP maps once with strict initialization thresholds and then relaxes them twice, each
time first halving ``init_min_num_inliers`` and then ``init_min_tri_angle``, and after each
relaxation it tries every initial pair again. On a set that cannot be mapped (raw frames of a
turntable: the static background gives every pair hundreds of inliers and no parallax) each
pass tries all pairs, and halving the inlier threshold lets no new pair in: those passes
repeat the one before, at 10-45 s each on a 60-view set.

This loop runs the same passes through pycolmap's ``IncrementalPipeline.reconstruct`` with the
same options, and leaves out an inlier relaxation only when it cannot change the outcome:

- the pass before ran out of initial pairs (a pass cut short by ``init_num_trials`` would try
  other pairs when repeated), and
- no image pair has between t/2 and 2t verified inliers (t = the threshold before halving).
  A pair needs t/2..t inliers, re-estimated from its verified ones, to pass only at t/2;
  re-estimating a pair's verified inliers with the same error threshold keeps nearly all of
  them, so a pair with 2t or more cannot fall below t. The angle relaxations always run.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

logger = logging.getLogger(__name__)

# IncrementalPipeline's callback ids (colmap/controllers/incremental_pipeline.h)
_INITIAL_PAIR_CALLBACK = 0
_NEXT_IMAGE_CALLBACK = 1


def _inlier_counts(cache: Any) -> list[int]:
    """Verified inlier matches of every image pair in the correspondence graph."""
    return list(cache.correspondence_graph.num_matches_between_all_images().values())


def _ran_out_of_pairs(mapper: Any, mapper_options: Any) -> bool:
    """True when no untried initial pair is left at these thresholds.

    Every pair a pass tries stays in the mapper's tried set, so after a pass that ran out
    this search estimates nothing; after one cut short it finds the pair the pass would try
    next. The scratch model is discarded, and the next pass resets what the search touched.
    """
    import pycolmap

    scratch = pycolmap.Reconstruction()
    mapper.begin_reconstruction(scratch)
    try:
        return mapper.find_initial_image_pair(mapper_options, -1, -1) is None
    finally:
        mapper.end_reconstruction(True)


def _inlier_relaxation_adds_pairs(counts: list[int], threshold: int) -> bool:
    return any(threshold // 2 <= c < 2 * threshold for c in counts)


def incremental_passes(db: Path, images: Path, options: Any) -> dict[int, Any]:
    """Incremental mapping of ``db`` -> {index: pycolmap.Reconstruction}, as COLMAP's
    ``incremental_mapping`` would give it, less the passes that would repeat the one before.

    ``options``: pycolmap.IncrementalPipelineOptions (seeds and threads already set).
    """
    import pycolmap

    options.image_path = str(images)
    manager = pycolmap.ReconstructionManager()
    database = pycolmap.Database.open(db)
    try:
        pipeline = pycolmap.IncrementalPipeline(options, database, manager)
    finally:
        database.close()
    cache = pipeline.database_cache
    n_images = cache.num_images()
    if n_images == 0:
        logger.warning("no images with matches in %s", db)
        return {}
    mapper = pycolmap.IncrementalMapper(cache)
    mapper_options = pipeline.options.get_mapper()
    counts = _inlier_counts(cache)
    found = [0]
    pipeline.add_callback(_INITIAL_PAIR_CALLBACK, lambda: found.__setitem__(0, found[0] + 1))
    # reconstruct() holds the GIL: Python runs a SIGTERM or Ctrl-C handler only inside a
    # callback, so one per registered image keeps a cancelled job from mapping on
    pipeline.add_callback(_NEXT_IMAGE_CALLBACK, lambda: None)
    stop = pycolmap.IncrementalPipelineStatus.STOP

    def run(label: str) -> bool:
        """One pass at the current thresholds -> whether mapping is finished."""
        t, before = time.perf_counter(), found[0]
        status = pipeline.reconstruct(mapper, mapper_options, False)
        logger.info("mapping pass %s (min %d inliers, %.3g deg): %d initial pair(s), %d of %d "
                    "images registered, %.1f s", label, mapper_options.init_min_num_inliers,
                    mapper_options.init_min_tri_angle, found[0] - before,
                    mapper.num_total_reg_images(), n_images, time.perf_counter() - t)
        return status == stop or mapper.num_total_reg_images() == n_images

    done = run("strict")
    for _ in range(2):  # COLMAP's kNumInitRelaxations
        if done:
            break
        threshold = mapper_options.init_min_num_inliers
        repeat = (not _inlier_relaxation_adds_pairs(counts, threshold)
                  and _ran_out_of_pairs(mapper, mapper_options))
        mapper_options.init_min_num_inliers = threshold // 2
        if repeat:
            logger.info("mapping pass at min %d inliers skipped: no pair has %d to %d "
                        "verified inliers, so it would repeat the pass before",
                        threshold // 2, threshold // 2, 2 * threshold - 1)
        else:
            mapper.reset_initialization_stats()
            if run("relaxed inliers"):
                break
        mapper_options.init_min_tri_angle /= 2
        mapper.reset_initialization_stats()
        done = run("relaxed angle")
    return {i: manager.get(i) for i in range(manager.size())}
