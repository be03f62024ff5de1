"""Structure from motion of one frame set: the matched database, then mapping with its tries
and judge; pycolmap's failures are an NA result, not a crash."""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from subscene.reconstruction.keypoints import cut_keypoints
from subscene.reconstruction.sfm.database import PhaseError, extract_and_match, shared_database
from subscene.reconstruction.sfm.features import Stationary, stationary_or_raise
from subscene.reconstruction.sfm.mapping import (
    MAX_OUTSIDE_OFTEN,
    MAX_OUTSIDE_OUTLINE,
    Mapped,
    Mapper,
    ModelJudge,
    map_with_retries,
    view_graph_without_cut,
)
from subscene.reconstruction.sfm.settings import ColmapSettings, quiet_colmap

if TYPE_CHECKING:
    from subscene.reconstruction.options import ReconstructOptions
    from subscene.reconstruction.status import ReconStatus

logger = logging.getLogger(__name__)


def run_sfm(images: Path, names: list[str], masks: Path | None, work: Path,
            opts: ReconstructOptions, settings: ColmapSettings, matcher: str,
            fixed_intrinsics: bool, single_camera: bool, status: ReconStatus) -> Any | None:
    """Extraction, matching and mapping -> the largest model (pycolmap.Reconstruction), or
    None with ``status.reason`` saying why; what SfM found goes into ``status``."""
    try:
        with quiet_colmap():
            db = _matched_database(work / "database.db", images, names, masks, opts, settings,
                                   matcher, single_camera, status)
            status.stationary_fraction = stationary_or_raise(db, settings, opts.max_stationary)
            t = time.perf_counter()
            logger.info("%s mapping", opts.engine)
            mapped = _map(db, images, masks, work, opts, settings, fixed_intrinsics, len(names),
                          status)
            status.seconds["map"] = round(time.perf_counter() - t, 3)
    except Stationary as exc:
        status.stationary_fraction, status.reason = exc.share, exc.reason()
        return None
    except PhaseError as exc:
        status.reason = f"{exc.phase} failed: {exc.__cause__}"
        return None
    except (RuntimeError, ValueError) as exc:
        # pycolmap raises RuntimeError on failed geometry; that is an NA result, not a crash
        status.reason = f"map failed: {exc}"
        return None
    return _chosen_model(mapped, opts.engine, len(names), status)


def _matched_database(db: Path, images: Path, names: list[str], masks: Path | None,
                      opts: ReconstructOptions, settings: ColmapSettings, matcher: str,
                      single_camera: bool, status: ReconStatus) -> Path:
    """``db`` matched, here or from the shared --database; status says how."""
    if opts.database is None:
        status.extraction = extract_and_match(db, images, names, settings, matcher,
                                              single_camera, status.seconds, opts.features,
                                              masks, opts.max_stationary)
        status.features = "built"
    else:
        status.features, status.extraction = shared_database(
            db, Path(opts.database), images, names, settings, matcher, single_camera, masks,
            status.seconds, opts.features, opts.max_stationary)
    return db


def _map(db: Path, images: Path, masks: Path | None, work: Path, opts: ReconstructOptions,
         settings: ColmapSettings, fixed_intrinsics: bool, n_images: int,
         status: ReconStatus) -> Mapped:
    """The mapping tries on ``db``, each model judged against the outlines."""
    model_dir = work / "models"
    model_dir.mkdir()
    cutout = opts.cutout()
    # the keypoints at the cut, the same for every attempt on this database
    near = (cut_keypoints(db, images, opts.cut_margin, cutout.black_threshold)
            if opts.cut_margin > 0 else None)
    graph = db
    if near is not None and opts.engine == "global":
        graph = work / "view_graph.db"
        status.cut_matches = view_graph_without_cut(db, graph, near, settings)
    mapper = Mapper(graph, images, settings, opts.engine, fixed_intrinsics, opts.max_map_seconds)
    judge = ModelJudge(images, masks, cutout, opts.occluders, settings, near)
    mapped = map_with_retries(mapper, model_dir, n_images, opts.seed, opts.map_attempts, judge)
    status.map_attempts = mapped.tries
    status.sparse_outside_fraction = mapped.chosen.judgement.outside
    return mapped


def _chosen_model(mapped: Mapped, engine: str, n_images: int, status: ReconStatus
                  ) -> Any | None:
    """The chosen try's largest model, with what the judge did to it in ``status``."""
    model = mapped.model
    if model is None:
        if engine == "incremental":
            why = "no initial image pair with enough verified matches: too little texture or overlap?"
        else:
            why = ("too few verified pairs or tracks, or a poor focal-length guess: try "
                   "--intrinsics or --engine incremental")
        status.reason = f"{engine} mapping found no model ({why})"
        return None
    status.n_models = len(mapped.chosen.models)
    done = mapped.judgement
    status.views_dropped, status.cut_observations = done.views_dropped, done.cut_observations
    status.sparse_outside_often_fraction = often = done.outside_often
    outside = status.sparse_outside_fraction
    if outside is not None and outside > MAX_OUTSIDE_OUTLINE:
        if often is not None and often > MAX_OUTSIDE_OFTEN:
            logger.warning("%.0f %% of the model's sparse points land outside the object's "
                           "outline in some view after %d tries, %.0f %% in several: its "
                           "cameras are probably wrong (try the other engine, or more views "
                           "with `subscene mask --samples`)", 100 * outside,
                           status.map_attempts, 100 * often)
        else:
            logger.info("%.0f %% of the model's sparse points land outside the object's "
                        "outline in some view after %d tries, but only %.0f %% in several: "
                        "the cameras agree with the outlines (points at the cut's edge or an "
                        "occluder's)", 100 * outside, status.map_attempts, 100 * (often or 0))
    logger.info("%d model(s); largest registers %d of %d images (%.1f s mapping)",
                len(mapped.chosen.models), model.num_reg_images(), n_images,
                status.seconds["map"])
    return model
