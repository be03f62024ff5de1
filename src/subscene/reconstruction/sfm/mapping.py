"""Mapping a matched database: tries with other seeds, and the judge that checks each model
against the object's outline (taking out the observations at the cut and the views whose
pose contradicts their outline) before the tries compare them."""

from __future__ import annotations

import logging
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from subscene.reconstruction.incremental import incremental_passes
from subscene.reconstruction.keypoints import drop_cut_matches, drop_cut_observations
from subscene.reconstruction.outline import CutoutOptions, outline_check
from subscene.reconstruction.sfm.settings import ColmapSettings

logger = logging.getLogger(__name__)


# A model whose sparse points land on background in some view more often than this has wrong
# cameras. On the demo's cut-out views correct models put 1-10 % there (pose error at the
# outline, mask padding), the thin banana's 16-21 %; GLOMAP's folded banana and multi truck
# models 38-100 %, and the incremental models 0.4-0.5 mm off the true mesh 27-30 %.
MAX_OUTSIDE_OUTLINE = 0.25

# ... but such a model is only reported as probably wrong when this share of its points also
# lands on background in several views (outline.often_views): correct demo models 0-8 %, the
# multi truck's among them (24-31 % in some view), GLOMAP's wrong multi truck model 48 %.
# The retries stay on the any-view share: of the multi truck's masked_colmap incremental
# seeds, the one at 31 % lay 0.42 mm from the mesh, the one at 30 % 0.30 mm.
MAX_OUTSIDE_OFTEN = 0.15


# A registered view is taken out of the model when more of the sparse points land on
# background in it than both of these: correct views of the demo put 1-9 % there (the median
# view 1-4 %), views registered 33-90 degrees off 17-56 % (multi truck and car).
MAX_VIEW_OUTSIDE = 0.05
VIEW_OUTSIDE_RATIO = 4.0


@dataclass
class Mapper:
    """One engine's mapping of the matched database ``db``: :meth:`map` is one try."""

    db: Path
    images: Path
    settings: ColmapSettings
    engine: str
    """incremental or global"""
    fixed_intrinsics: bool
    max_map_seconds: int | None = None

    def map(self, out: Path, seed: int) -> dict:
        """The models of one try with ``seed``, by index (written under ``out``)."""
        import pycolmap

        pycolmap.set_random_seed(seed)
        pipeline = self.settings.pipeline
        pipeline.random_seed = seed
        pipeline.mapper.random_seed = seed
        if self.engine == "incremental":
            pipeline.triangulation.random_seed = seed
            if self.max_map_seconds:
                # COLMAP's runtime cap counts from its own Run(); our pass loop would bypass it
                return pycolmap.incremental_mapping(self.db, self.images, out, options=pipeline)
            return incremental_passes(self.db, self.images, pipeline)
        # Calibration writes its focal lengths and relative poses into the database: every
        # attempt starts from its own copy of the matched one, so that a retry with another seed
        # is a fresh try, not a calibration of calibrated pairs.
        own = out / "database.db"
        shutil.copyfile(self.db, own)
        if not self.fixed_intrinsics:
            # GLOMAP relies on focal-length priors; without them, estimate focal lengths from the
            # fundamental matrices first (COLMAP's view_graph_calibrator).
            calib = pycolmap.ViewGraphCalibrationOptions()
            calib.random_seed = seed
            if not pycolmap.calibrate_view_graph(own, calib):
                logger.warning("view-graph calibration failed; global mapping uses default focals")
        try:
            return pycolmap.global_mapping(own, self.images, out, options=pipeline)
        finally:
            own.unlink(missing_ok=True)


def adjust(model: Any, settings: ColmapSettings) -> None:
    """Global bundle adjustment of ``model``, refining the intrinsics its mapping refined
    (none with --intrinsics; --colmap-option may change which)."""
    import pycolmap

    pipeline = settings.pipeline
    if isinstance(pipeline, pycolmap.IncrementalPipelineOptions):
        refine = (pipeline.ba_refine_focal_length, pipeline.ba_refine_principal_point,
                  pipeline.ba_refine_extra_params)
    else:
        glomap = pipeline.mapper.bundle_adjustment
        refine = (glomap.refine_focal_length, glomap.refine_principal_point,
                  glomap.refine_extra_params)
    ba = pycolmap.BundleAdjustmentOptions()
    ba.ceres.solver_options.num_threads = 1  # repeatable, like incremental mapping
    ba.refine_focal_length, ba.refine_principal_point, ba.refine_extra_params = refine
    pycolmap.bundle_adjustment(model, ba)


def adjust_without_cut(model: Any, near: dict[int, np.ndarray], settings: ColmapSettings
                        ) -> dict[str, int]:
    """Adjust the model again without its observations of the keypoints ``near`` marks at
    the cut -> {"observations", "points"} taken out (see keypoints.py)."""
    observations, points = drop_cut_observations(model, near)
    if observations:
        adjust(model, settings)
        logger.info("adjusted the model again without %d observations of keypoints at the "
                    "cut (%d points left with under two views)", observations, points)
    return {"observations": observations, "points": points}


def view_graph_without_cut(db: Path, graph: Path, near: dict[int, np.ndarray],
                            settings: ColmapSettings) -> dict[str, int]:
    """Copy the matched ``db`` to ``graph`` without the verified matches of the keypoints
    ``near`` marks at the cut, for global mapping -> {"matches", "pairs"} taken out (pairs:
    left under the verification's minimum of inliers). See keypoints.py."""
    shutil.copyfile(db, graph)
    matches, pairs = drop_cut_matches(graph, near, settings.verification.min_num_inliers)
    logger.info("global mapping's view graph leaves out %d verified matches of keypoints at "
                "the cut (%d pairs fell under %d inliers)", matches, pairs,
                settings.verification.min_num_inliers)
    return {"matches": matches, "pairs": pairs}


def drop_views_against_outline(model: Any, shares: dict[int, float], settings: ColmapSettings
                                ) -> list[str]:
    """Deregister the views whose pose contradicts their own outline, then bundle-adjust the
    rest -> the names of the views dropped.

    Incremental mapping can register a view or two on the wrong side of a small object
    (the multi truck's frames 143 and 145, 33-36 degrees off among 49 views within 2); CPU
    stereo then pairs them with their neighbours and smears the cloud. Another seed redoes
    the whole mapping and may go wrong elsewhere; the views are simply left out. When many
    views disagree the model itself is wrong, and this is left to the retries."""
    if not shares:
        return []
    limit = max(MAX_VIEW_OUTSIDE, VIEW_OUTSIDE_RATIO * float(np.median(list(shares.values()))))
    bad = sorted(i for i, share in shares.items() if share > limit)
    if not bad or len(bad) > len(shares) // 4:
        return []
    names = [model.images[i].name for i in bad]
    for i in bad:
        model.deregister_frame(model.images[i].frame_id)
    adjust(model, settings)
    logger.info("dropped %d view(s) whose pose contradicts their outline (%s: %s of their "
                "sparse points on background, limit %.0f %%)", len(bad), ", ".join(names),
                ", ".join(f"{100 * shares[i]:.0f} %" for i in bad), 100 * limit)
    return names


def largest(models: dict) -> Any:
    return max(models.values(), key=lambda r: (r.num_reg_images(), r.num_points3D()),
               default=None)


@dataclass
class Judgement:
    """What the judge found in one model, and what it changed there."""

    outside: float | None = None
    """share of the sparse points on background in some view; None: not cut out (or no judge)"""
    outside_often: float | None = None
    """the same in several views (:func:`~subscene.reconstruction.outline.often_views`)"""
    views_dropped: list[str] = field(default_factory=list)
    cut_observations: dict[str, int] | None = None

    @property
    def wrong(self) -> bool:
        """The model's cameras contradict the object's outline."""
        return self.outside is not None and self.outside > MAX_OUTSIDE_OUTLINE


@dataclass
class Attempt:
    """One mapping try: its models, the largest of them as judged, and the verdict."""

    models: dict
    judged: Any | None
    """the largest model when it was judged (pycolmap.Reconstruction; None: no model)"""
    judgement: Judgement

    @property
    def n_registered(self) -> int:
        """Images the judged model registers (after the judge took its views out)."""
        return self.judged.num_reg_images() if self.judged is not None else 0


@dataclass
class Mapped:
    """The tries' outcome: the chosen try and how many ran."""

    chosen: Attempt
    tries: int

    @property
    def model(self) -> Any | None:
        """The chosen try's largest model."""
        return largest(self.chosen.models)

    @property
    def judgement(self) -> Judgement:
        """The judge's verdict on :attr:`model` (a blank one for a model it did not see)."""
        if self.model is not None and self.model is self.chosen.judged:
            return self.chosen.judgement
        return Judgement()


Judge = Callable[[Any], Judgement]
"""a model -> the judge's verdict on it (the judge may change the model)"""


class ModelJudge:
    """Checks a model against the object's outline in cut-out views: first adjusts it without
    the observations of keypoints at the cut (``near``), then takes out the views whose pose
    contradicts their outline, then measures how many points land on background."""

    def __init__(self, images: Path, masks: Path | None, cutout: CutoutOptions,
                 occluders: Path | None, settings: ColmapSettings,
                 near: dict[int, np.ndarray] | None) -> None:
        self.images, self.masks, self.cutout, self.occluders = images, masks, cutout, occluders
        self.settings, self.near = settings, near

    def _check(self, model: Any):
        return outline_check(model, self.images, self.masks, self.cutout, self.occluders)

    def __call__(self, model: Any) -> Judgement:
        done = Judgement()
        if self.near is not None:
            # first, so that the outline check sees the model without them
            done.cut_observations = adjust_without_cut(model, self.near, self.settings)
        check = self._check(model)
        if check is None:
            return done
        done.views_dropped = drop_views_against_outline(model, check.view_shares, self.settings)
        if done.views_dropped:
            # bundle adjustment moved the points: check what is left
            check = self._check(model)
        if check is None:
            return done
        done.outside, done.outside_often = check.outside, check.outside_often
        return done

def map_with_retries(mapper: Any, model_dir: Path, n_images: int, seed: int, attempts: int,
                     judge: Judge | None = None) -> Mapped:
    """Map again with other seeds while the largest model misses views or contradicts the
    object's outline -> the chosen try (``mapper``: a :class:`Mapper`, or anything with its
    ``engine`` and ``map(out, seed)``; try k uses ``seed + k``).

    Incremental mapping on a turntable sometimes splits into two models, and which views it
    keeps depends on RANSAC draws; a few more tries on the same matches are cheap when they
    help. A try that finds no larger model than the best so far ends the retries, and so
    does a first try that registers under a quarter of the views (failing mappings are the
    slowest jobs of a run), except a global mapping that found no model at all.

    ``judge`` catches a model that registers every view with wrong cameras (its
    :attr:`Judgement.outside`: the share of its sparse points outside the object's outline,
    None where the views are not cut out); another seed is tried then, and the most
    consistent model is kept.
    """
    best: tuple[tuple, Attempt] | None = None
    best_n = -1
    for attempt in range(attempts):
        out = model_dir / f"attempt{attempt}"
        out.mkdir()
        models = mapper.map(out, seed + attempt)
        judged = largest(models)
        # (the judge may take views out of the model: count them after it)
        verdict = judge(judged) if judge is not None and judged is not None else Judgement()
        current = Attempt(models, judged, verdict)
        n, outside = current.n_registered, verdict.outside
        logger.info("mapping attempt %d: largest model registers %d of %d images%s",
                    attempt + 1, n, n_images, "" if outside is None else
                    f", {100 * outside:.0f} % of its sparse points outside the outline")
        # An empty try is no better than a wrong model, and neither is a fragment of a few
        # views that fits its outlines (the multi truck's third seed: 2 of 51 views, 3 %):
        # it would be NA. Only a model with half the views or more can displace a wrong one.
        key = (n >= 0.5 * n_images and not verdict.wrong, n, -(outside or 0.0))
        if best is None or key > best[0]:
            best = (key, current)
        if verdict.wrong:
            # GLOMAP's global positioning starts from random positions and can settle in a
            # folded solution (the demo banana's end-on views mirrored), and incremental
            # mapping can register a view on the wrong side: another seed, not another pass.
            logger.info("mapping attempt %d: the model's cameras contradict the object's "
                        "outline; trying another seed", attempt + 1)
            continue
        if n >= 0.9 * n_images:
            return Mapped(current, attempt + 1)
        if not models and mapper.engine == "global":
            # GLOMAP starts global positioning from random positions and can collapse there
            # (bundle adjustment then drops every track: no model), depending on the seed: the
            # demo banana's and multi truck's masked_colmap sets failed at seed 0 and mapped at
            # seed 1. Another seed is worth a try; two empty tries in a row end the tries below.
            logger.info("global mapping attempt %d found no model; trying another seed",
                        attempt + 1)
        elif n < 0.25 * n_images:
            # A split turntable model keeps about half the views in each part; a quarter or
            # less means the views do not connect, and another seed will not join them.
            logger.info("mapping attempt %d registers under a quarter of the images; the "
                        "views do not connect, no further attempts", attempt + 1)
            return Mapped(best[1], attempt + 1)
        if attempt > 0 and n <= best_n:
            # another seed found no larger model: the views do not connect (not an unlucky
            # split), and a failing mapping is the slowest job of a run; stop here
            logger.info("mapping attempt %d found no larger model; no further attempts",
                        attempt + 1)
            return Mapped(best[1], attempt + 1)
        best_n = max(best_n, n)
    assert best is not None  # attempts >= 1
    return Mapped(best[1], attempts)
