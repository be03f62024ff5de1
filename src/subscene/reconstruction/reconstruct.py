"""``subscene reconstruct``: structure from motion of one subscene with pycolmap (CPU).

SIFT features → exhaustive or sequential matching → incremental (COLMAP) or global (GLOMAP)
mapping → the largest model, its sparse cloud, a camera table, a status report, and a denser
cloud (COLMAP MVS where pycolmap has CUDA, else :mod:`subscene.reconstruction.stereo`).

SfM failing on a subscene is a result, not an error: it is recorded as ``status: NA`` with the
reason, so the workflow carries on with the other objects. Bad input (no images, a missing
mask) raises :class:`~subscene.core.errors.InputError`.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import hashlib
import json
import logging
import math
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from subscene.core.atomic import atomic_path, exit_on_sigterm, remove_stale_temps
from subscene.core.colmap_io import (
    camera_rows,
    intrinsics_dict,
    param_names,
    points_arrays,
    write_cameras_csv,
)
from subscene.core.errors import ConfigError, InputError
from subscene.core.jsonio import json_safe, read_json, write_json
from subscene.core.options import add_options, coerce, from_args, opt, validate
from subscene.core.plyio import write_ply
from subscene.reconstruction.incremental import incremental_passes
from subscene.reconstruction.isolate import ChildCrashed, run_forked
from subscene.reconstruction.keypoints import (
    apply_masks,
    cut_keypoints,
    drop_cut_matches,
    drop_cut_observations,
)
from subscene.reconstruction.options import DensifyOptions
from subscene.reconstruction.outline import CutoutOptions, outline_check
from subscene.reconstruction.stationary import sample_pairs, stationary_share
from subscene.reconstruction.stereo import densify

logger = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp")
ENGINES = ("incremental", "global")
MATCHERS = ("auto", "exhaustive", "sequential")
DENSE_MODES = ("auto", "cuda", "cpu", "none")
CAMERA_MODELS = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV")
UNITS_SFM = "sfm"
"""the units label of a cloud before scaling (SfM units, arbitrary scale); "mm" after"""


@dataclass(frozen=True)
class ReconstructOptions:
    """How to reconstruct one subscene."""

    engine: str = opt("incremental", choices=ENGINES)
    """mapping engine: incremental (COLMAP) or global (GLOMAP)"""
    matcher: str = opt("auto", choices=MATCHERS)
    """exhaustive, sequential (video order, by file name), or auto: exhaustive up to
    --exhaustive-max-images images, sequential beyond"""
    exhaustive_max_images: int = opt(100, min=2)
    """with matcher auto, the largest set matched exhaustively (a 360° turntable video needs
    its last frames matched to its first, which sequential matching without a vocabulary tree
    does not do; 60 samples plus the frames `subscene mask --adaptive` adds stay under it)"""
    sequential_overlap: int = opt(10, min=1, flag="--overlap")
    """sequential matching: each image is matched to this many following images, plus images
    at quadratic offsets (1, 2, 4, 8, ...)"""
    filter_stationary: bool = False
    """drop matches that do not move between two images (COLMAP's filter_stationary_matches;
    off by default, like the SfM defaults the paper used): with a fixed camera (turntable),
    background left inside the object's box stays put while the object turns, and those
    matches tie the object's motion to the background"""
    max_stationary: float = opt(0.5, min=0.0, max=1.0)
    """a frame set whose verified matches mostly stand still (more than this share move at most
    COLMAP's stationary_matches_max_error, 4 px) is NA before mapping, and with exhaustive
    matching as soon as 40 sampled pairs show it: a fixed camera saw a static background and a
    moving object, two motions no SfM engine can map as one (the demo's raw frames:
    89-99.6 %, its cut-out and controlled views: 1-14 %); 1: map anyway"""
    camera_model: str = opt("SIMPLE_RADIAL", choices=CAMERA_MODELS)
    """COLMAP camera model, one camera shared by all images; focal length and distortion are
    estimated (unknown intrinsics, as in the paper)"""
    intrinsics: Path | None = None
    """camera.json ({"model", "width", "height", "fx", "fy", "cx", "cy"}, optional
    "pixel_convention": "opencv" (default, as `subscene synth` writes) or "colmap") with known
    intrinsics, kept fixed in bundle adjustment; rescaled when the images are a resized copy"""
    occluders: Path | None = None
    """occluders.png of `subscene mask` (static pixels inside the object's box): CPU stereo
    leaves their edge out (--dense-occluder-margin-px), and its outline check does not count
    a view where one of them hides the object"""
    max_features: int | None = opt(None, min=1)
    """SIFT features per image; none: 8192, or 16384 with masks (COLMAP caps features before
    it applies the mask)"""
    cut_margin: float = opt(2.0, min=0.0)
    """keypoints closer than this many of their own SIFT scales to black pixels (at or below
    --dense-black-threshold) describe the cut in a cut-out view (the outline, a static
    occluder's edge), not the object (see keypoints.py): incremental mapping takes their
    observations out of the model after mapping and adjusts it again, global mapping leaves
    their verified matches out of its view graph; 0: keep them (the workflow's frames that are
    not cut out: raw, controlled, and masked_colmap, whose mask leaves the image whole)"""
    max_image_size: int | None = opt(None, min=16)
    """downscale images for feature extraction to this longest side (keypoints stay in
    full-resolution pixels); none: full size"""
    dense: str = opt("auto", choices=DENSE_MODES)
    """cuda (COLMAP patch-match MVS), cpu (rectified stereo pairs,
    subscene.reconstruction.densify), none, or auto (cuda when pycolmap has it, else cpu)"""
    min_registered: int | None = opt(None, min=1)
    """fewest registered images for status ok; none: max(5, half the images)"""
    max_map_seconds: int | None = opt(None, min=1)
    """stop incremental mapping after this long and keep what it has (a struggling mapper on
    a bad subscene can take many minutes); none: no limit"""
    threads: int = opt(-1, min=-1)
    """CPU threads for feature extraction, matching, global mapping and CPU stereo (incremental
    mapping runs on one, where it is repeatable); -1: all cores (give the workflow rule's
    threads so that parallel jobs do not oversubscribe the machine)"""
    seed: int = opt(0, min=0)
    """random seed of RANSAC and mapping (a mapping retry uses seed + attempt)"""
    map_attempts: int = opt(3, min=1)
    """mapping tries (other seeds) while the largest model registers < 90% of the images or
    puts over a quarter of its points outside the object's outline (cut-out views); a try
    that registers no more images than the best one so far, or under a quarter of them
    (nothing to join: the views do not connect), stops the tries"""
    database: Path | None = None
    """matched feature database shared by the runs on one frame set (e.g. both engines):
    reused when it was made from the same images, masks and extraction/matching settings,
    else built and written there; none: a private one"""
    features: Path | None = None
    """unmatched SIFT database shared by the runs on the same frames with and without COLMAP
    masks (raw, masked_colmap): extracted once without masks, and a run with masks keeps the
    keypoints inside them, which is what COLMAP's own masking does (it detects on the whole
    image, then drops the keypoints under the mask); reused when made from the same images
    and extraction settings, else built and written there; none: extract in every run"""
    colmap: tuple[str, ...] = opt((), cli=False)
    """pycolmap settings as SECTION.KEY=VALUE (sections: see COLMAP_SECTIONS), applied over
    the ones this stage chooses; the command line gives them as repeated --colmap-option"""
    densify: DensifyOptions = opt(factory=DensifyOptions, cli=False)
    """CPU stereo settings (--dense-* options)"""

    def dense_options(self) -> DensifyOptions:
        """The CPU stereo settings, on this stage's threads."""
        return replace(self.densify, threads=self.threads)

    def cutout(self) -> CutoutOptions:
        """How the keypoints at the cut, the mapping judge and CPU stereo read a cut-out view."""
        return self.dense_options().cutout()

    def __post_init__(self) -> None:
        validate(self, "reconstruct")
        if self.threads == 0:
            raise ConfigError("reconstruct threads (--threads): 0 threads; give a positive "
                              "number or -1 for all cores")
        object.__setattr__(self, "colmap", tuple(self.colmap))
        for item in self.colmap:
            parse_colmap_option(item)


# what --colmap-option SECTION means: the pycolmap options object it is applied to
COLMAP_SECTIONS: dict[str, str] = {
    "reader": "ImageReaderOptions (camera model and parameters, mask path)",
    "extraction": "FeatureExtractionOptions (max_image_size, num_threads, sift.*)",
    "sift": "SiftExtractionOptions, the same as extraction.sift (peak_threshold, "
            "max_num_features, ...)",
    "matching": "FeatureMatchingOptions (guided_matching, max_num_matches, sift.max_ratio, ...)",
    "verification": "TwoViewGeometryOptions (min_num_inliers, ransac.max_error, ...)",
    "sequential": "SequentialPairingOptions (overlap, quadratic_overlap, ...)",
    "exhaustive": "ExhaustivePairingOptions (block_size)",
    "mapping": "the engine's pipeline options (IncrementalPipelineOptions or "
               "GlobalPipelineOptions)",
    "incremental": "IncrementalPipelineOptions (only with --engine incremental)",
    "global": "GlobalPipelineOptions (only with --engine global)",
}


def parse_colmap_option(text: str) -> tuple[str, list[str], str]:
    """``"sift.peak_threshold=0.004"`` -> ``("sift", ["peak_threshold"], "0.004")``."""
    what = f"reconstruct colmap option {text!r} (--colmap-option)"
    key, sep, value = str(text).partition("=")
    parts = [p.strip() for p in key.strip().split(".")]
    if not sep or len(parts) < 2 or any(not p for p in parts):
        raise ConfigError(f"{what}: give SECTION.KEY=VALUE, e.g. sift.peak_threshold=0.004")
    if parts[0] not in COLMAP_SECTIONS:
        raise ConfigError(f"{what}: unknown section {parts[0]!r}; sections: "
                          + "; ".join(f"{k} = {v}" for k, v in COLMAP_SECTIONS.items()))
    return parts[0], parts[1:], value.strip()


# --------------------------------------------------------------------------- inputs

def list_images(images: Path) -> list[str]:
    if not images.is_dir():
        raise InputError(f"images folder not found: {images}")
    names = sorted(p.name for p in images.iterdir()
                   if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not names:
        raise InputError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {images}")
    return names


def check_masks(masks: Path, names: list[str]) -> None:
    if not masks.is_dir():
        raise InputError(f"masks folder not found: {masks}")
    missing = [n for n in names if not (masks / f"{n}.png").is_file()]
    if missing:
        more = f" and {len(missing) - 1} more" if len(missing) > 1 else ""
        raise InputError(f"no mask for image {missing[0]}{more}: expected "
                         f"{masks / (missing[0] + '.png')} (COLMAP naming <image>.png)")


def image_sizes(images: Path, names: list[str]) -> dict[str, tuple[int, int]]:
    sizes = {}
    for n in names:
        img = cv2.imread(str(images / n), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise InputError(f"cannot read image {images / n}; remove it or re-export it")
        sizes[n] = (int(img.shape[1]), int(img.shape[0]))
    return sizes


def load_intrinsics(path: Path, width: int, height: int) -> tuple[str, list[float]]:
    """(COLMAP model name, params) from camera.json, rescaled to images of width x height."""
    cam = read_json(path, "intrinsics file")
    model = str(cam.get("model", "PINHOLE")).upper()
    if model not in CAMERA_MODELS and model != "FULL_OPENCV":
        raise InputError(f"{path}: camera model {model!r} not supported; use one of "
                         f"{', '.join(CAMERA_MODELS)}")
    names = {"SIMPLE_PINHOLE": 3, "PINHOLE": 4, "SIMPLE_RADIAL": 4, "RADIAL": 5,
             "OPENCV": 8, "FULL_OPENCV": 12}[model]
    keys = param_names(model, names)
    try:
        params = [float(cam[k]) for k in keys]
        cw, ch = int(cam["width"]), int(cam["height"])
    except KeyError as exc:
        raise InputError(f"{path}: key {exc} missing (model {model} needs "
                         f"width, height, {', '.join(keys)})") from exc
    convention = str(cam.get("pixel_convention", "opencv")).split(":")[0].strip().lower()
    if convention not in ("opencv", "colmap"):
        raise InputError(f"{path}: pixel_convention {convention!r} unknown; use 'opencv' "
                         "(top-left pixel centre at 0,0) or 'colmap' (at 0.5,0.5)")
    if convention == "opencv":
        # COLMAP puts the top-left pixel's centre at (0.5, 0.5)
        for i, k in enumerate(keys):
            if k in ("cx", "cy"):
                params[i] += 0.5
    if (cw, ch) != (width, height):
        sx, sy = width / cw, height / ch
        if abs(sx - sy) > 0.01:
            raise InputError(
                f"{path} is for {cw}x{ch} images but the images are {width}x{height} (another "
                "aspect ratio: cropped?); give intrinsics for these images")
        logger.info("rescaling intrinsics from %dx%d to %dx%d", cw, ch, width, height)
        for i, k in enumerate(keys):
            if k in ("f", "fx", "cx"):
                params[i] *= sx
            elif k in ("fy", "cy"):
                params[i] *= sy
    return model, params


def default_min_registered(n_images: int) -> int:
    return max(5, math.ceil(0.5 * n_images))


# --------------------------------------------------------------------------- pycolmap settings

@dataclass
class _Colmap:
    """Every pycolmap options object of one run, built (and overridden) before any work."""

    reader: Any
    extraction: Any
    matching: Any
    verification: Any
    sequential: Any
    exhaustive: Any
    pipeline: Any  # IncrementalPipelineOptions or GlobalPipelineOptions


def _colmap_settings(opts: ReconstructOptions, camera: tuple[str, list[float]] | None,
                     masks: Path | None) -> _Colmap:
    import pycolmap

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera[0] if camera else opts.camera_model
    if camera:
        reader.camera_params = ",".join(f"{v:.10g}" for v in camera[1])
    if masks is not None:
        reader.mask_path = str(masks)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.use_gpu = pycolmap.has_cuda
    extraction.num_threads = opts.threads
    extraction.sift.max_num_features = opts.max_features or (16384 if masks else 8192)
    if opts.max_image_size:
        extraction.max_image_size = opts.max_image_size
    matching = pycolmap.FeatureMatchingOptions()
    matching.use_gpu = pycolmap.has_cuda
    matching.num_threads = opts.threads
    verification = pycolmap.TwoViewGeometryOptions()
    verification.ransac.random_seed = opts.seed
    verification.filter_stationary_matches = opts.filter_stationary
    # An object turning before the camera is never a planar scene, but a thin one (a banana)
    # fits a homography within 4 px almost as well as a fundamental matrix: at COLMAP's 0.8
    # its pairs became PLANAR_OR_PANORAMIC (206 of 215 on the demo banana), GLOMAP's
    # calibration found no pair and incremental mapping no initial pair.
    verification.max_H_inlier_ratio = 0.95
    sequential = pycolmap.SequentialPairingOptions()
    sequential.overlap = opts.sequential_overlap
    sequential.quadratic_overlap = True
    # loop detection needs a vocabulary tree file, which we do not ship
    sequential.loop_detection = False
    sequential.num_threads = opts.threads
    if opts.engine == "incremental":
        pipeline = pycolmap.IncrementalPipelineOptions()
        if opts.max_map_seconds:
            pipeline.max_runtime_seconds = int(math.ceil(opts.max_map_seconds))
        if camera is not None:
            pipeline.ba_refine_focal_length = False
            pipeline.ba_refine_principal_point = False
            pipeline.ba_refine_extra_params = False
            pipeline.mapper.abs_pose_refine_focal_length = False
            pipeline.mapper.abs_pose_refine_extra_params = False
    else:
        pipeline = pycolmap.GlobalPipelineOptions()
        pipeline.mapper.global_positioning.use_gpu = pycolmap.has_cuda
        pipeline.mapper.bundle_adjustment.ceres.use_gpu = pycolmap.has_cuda
        if camera is not None:
            ba = pipeline.mapper.bundle_adjustment
            ba.refine_focal_length = False
            ba.refine_principal_point = False
            ba.refine_extra_params = False
    # Incremental mapping on two threads is not repeatable bit for bit (the demo's controlled
    # truck: 4406 or 4407 points on one matched database, and two different models
    # downstream); on one it is, at 0-17 % more mapping time (truck 10.0 -> 10.2 s, broccoli
    # 21.5 -> 25.3 s).
    pipeline.num_threads = 1 if opts.engine == "incremental" else opts.threads
    settings = _Colmap(reader, extraction, matching, verification, sequential,
                       pycolmap.ExhaustivePairingOptions(), pipeline)
    for item in opts.colmap:
        _apply_colmap_option(settings, item, opts.engine)
    return settings


def _option_keys(obj: Any) -> list[str]:
    return sorted(obj.todict()) if hasattr(obj, "todict") else []


def _apply_colmap_option(settings: _Colmap, text: str, engine: str) -> None:
    """Set one SECTION.KEY=VALUE on its pycolmap object; ConfigError names what is wrong."""
    section, keys, value = parse_colmap_option(text)
    what = f"reconstruct colmap option {text!r} (--colmap-option)"
    if section in ENGINES and section != engine:
        logger.info("%s applies to the %s engine only; not used with %s", text, section, engine)
        return
    if section in ("mapping", *ENGINES):
        target = settings.pipeline
    elif section == "sift":
        target = settings.extraction.sift
    else:
        target = getattr(settings, section)
    path = section
    for key in keys:
        if key not in _option_keys(target):
            raise ConfigError(f"{what}: {type(target).__name__} ({path}) has no option {key!r}; "
                              f"its options: {', '.join(_option_keys(target))}")
        parent, target, path = target, getattr(target, key), f"{path}.{key}"
    if _option_keys(target):
        raise ConfigError(f"{what}: {path} is a group of options; give {path}.KEY=VALUE with KEY "
                          f"one of {', '.join(_option_keys(target))}")
    try:
        setattr(parent, keys[-1], _colmap_value(target, value, what))
    except TypeError as exc:
        raise ConfigError(f"{what}: {value!r} is not accepted for {path} "
                          f"(now {target!r}): {exc}") from exc


def _colmap_value(current: Any, text: str, what: str) -> Any:
    """``text`` as the type of the option's current value (bool, int, float, str, enum)."""
    members = getattr(type(current), "__members__", None)
    if members:
        by_name = {k.lower(): v for k, v in members.items()}
        if text.lower() not in by_name:
            raise ConfigError(f"{what}: {text!r} is not one of {', '.join(members)}")
        return by_name[text.lower()]
    if isinstance(current, bool):
        return coerce(bool, text, what)
    for tp in (int, float):
        if isinstance(current, tp):
            return coerce(tp, text, what)
    return text


# --------------------------------------------------------------------------- SfM

@contextlib.contextmanager
def _quiet_colmap() -> Iterator[None]:
    """COLMAP logs every step at INFO to stderr; keep warnings unless we are debugging."""
    import pycolmap

    old = pycolmap.logging.minloglevel
    if not logger.isEnabledFor(logging.DEBUG):
        pycolmap.logging.minloglevel = 1
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = old


def _device():
    """CUDA for SIFT where pycolmap has it; the CPU wheels from PyPI do not."""
    import pycolmap

    return pycolmap.Device.cuda if pycolmap.has_cuda else pycolmap.Device.cpu


def _extract(db: Path, images: Path, names: list[str], settings: _Colmap,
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
                              extraction_options=settings.extraction, device=_device())


def _match(db: Path, matcher: str, settings: _Colmap, pairs: Path | None = None) -> None:
    """Match ``db`` by ``matcher``, or only the image pairs listed in ``pairs`` (one
    "name1 name2" per line; a later matching skips the pairs already matched)."""
    import pycolmap

    if pairs is not None:
        pycolmap.match_image_pairs(
            db, matching_options=settings.matching,
            pairing_options=pycolmap.ImportedPairingOptions(match_list_path=str(pairs)),
            verification_options=settings.verification, device=_device())
    elif matcher == "exhaustive":
        pycolmap.match_exhaustive(db, matching_options=settings.matching,
                                  pairing_options=settings.exhaustive,
                                  verification_options=settings.verification, device=_device())
    else:
        pycolmap.match_sequential(db, matching_options=settings.matching,
                                  pairing_options=settings.sequential,
                                  verification_options=settings.verification, device=_device())


# RANSAC seeds tried when pycolmap crashes while verifying matches (see isolate.py)
MATCH_TRIES = 3


def _match_guarded(db: Path, matcher: str, settings: _Colmap, pairs: Path | None = None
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
                run_forked("pycolmap matching", _match, db, matcher, settings, pairs)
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


def _map(db: Path, images: Path, model_dir: Path, opts: ReconstructOptions, settings: _Colmap,
         seed: int, fixed_intrinsics: bool) -> dict:
    import pycolmap

    pycolmap.set_random_seed(seed)
    pipeline = settings.pipeline
    pipeline.random_seed = seed
    pipeline.mapper.random_seed = seed
    if opts.engine == "incremental":
        pipeline.triangulation.random_seed = seed
        if opts.max_map_seconds:
            # COLMAP's runtime cap counts from its own Run(); our pass loop would bypass it
            return pycolmap.incremental_mapping(db, images, model_dir, options=pipeline)
        return incremental_passes(db, images, pipeline)
    # Calibration writes its focal lengths and relative poses into the database: every
    # attempt starts from its own copy of the matched one, so that a retry with another seed
    # is a fresh try, not a calibration of calibrated pairs.
    own = model_dir / "database.db"
    shutil.copyfile(db, own)
    if not fixed_intrinsics:
        # GLOMAP relies on focal-length priors; without them, estimate focal lengths from the
        # fundamental matrices first (COLMAP's view_graph_calibrator).
        calib = pycolmap.ViewGraphCalibrationOptions()
        calib.random_seed = seed
        if not pycolmap.calibrate_view_graph(own, calib):
            logger.warning("view-graph calibration failed; global mapping uses default focals")
    try:
        return pycolmap.global_mapping(own, images, model_dir, options=pipeline)
    finally:
        own.unlink(missing_ok=True)


@dataclass
class _Mended:
    """What the mapping judge changed in one model."""

    views_dropped: list[str] = field(default_factory=list)
    cut_observations: dict[str, int] | None = None
    outside_often: float | None = None  # the outline check's share outside in several views


@dataclass
class _Sfm:
    """What extraction, matching and mapping gave: the largest model, or None and why."""

    model: Any | None  # pycolmap.Reconstruction
    reason: str = ""
    features: str | None = None
    extraction: str | None = None
    n_models: int | None = None
    map_attempts: int | None = None
    sparse_outside_fraction: float | None = None
    sparse_outside_often_fraction: float | None = None
    stationary_fraction: float | None = None
    views_dropped: list[str] = field(default_factory=list)
    cut_observations: dict[str, int] | None = None
    cut_matches: dict[str, int] | None = None
    seconds: dict[str, float] = field(default_factory=dict)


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


def _adjust(model: Any, settings: _Colmap) -> None:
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


def _adjust_without_cut(model: Any, near: dict[int, np.ndarray], settings: _Colmap
                        ) -> dict[str, int]:
    """Adjust the model again without its observations of the keypoints ``near`` marks at
    the cut -> {"observations", "points"} taken out (see keypoints.py)."""
    observations, points = drop_cut_observations(model, near)
    if observations:
        _adjust(model, settings)
        logger.info("adjusted the model again without %d observations of keypoints at the "
                    "cut (%d points left with under two views)", observations, points)
    return {"observations": observations, "points": points}


def _view_graph_without_cut(db: Path, graph: Path, near: dict[int, np.ndarray],
                            settings: _Colmap) -> dict[str, int]:
    """Copy the matched ``db`` to ``graph`` without the verified matches of the keypoints
    ``near`` marks at the cut, for global mapping -> {"matches", "pairs"} taken out (pairs:
    left under the verification's minimum of inliers). See keypoints.py."""
    shutil.copyfile(db, graph)
    matches, pairs = drop_cut_matches(graph, near, settings.verification.min_num_inliers)
    logger.info("global mapping's view graph leaves out %d verified matches of keypoints at "
                "the cut (%d pairs fell under %d inliers)", matches, pairs,
                settings.verification.min_num_inliers)
    return {"matches": matches, "pairs": pairs}


def _drop_views_against_outline(model: Any, shares: dict[int, float], settings: _Colmap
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
    _adjust(model, settings)
    logger.info("dropped %d view(s) whose pose contradicts their outline (%s: %s of their "
                "sparse points on background, limit %.0f %%)", len(bad), ", ".join(names),
                ", ".join(f"{100 * shares[i]:.0f} %" for i in bad), 100 * limit)
    return names


def _largest(models: dict) -> Any:
    return max(models.values(), key=lambda r: (r.num_reg_images(), r.num_points3D()),
               default=None)


def _map_with_retries(db: Path, images: Path, model_dir: Path, opts: ReconstructOptions,
                      settings: _Colmap, fixed_intrinsics: bool, n_images: int,
                      judge: Callable[[Any], float | None] | None = None
                      ) -> tuple[dict, int, float | None]:
    """Map again with other seeds while the largest model misses views or contradicts the
    object's outline -> (models, attempts, the chosen model's share of points outside it).

    Incremental mapping on a turntable sometimes splits into two models, and which views it
    keeps depends on RANSAC draws; a few more tries on the same matches are cheap when they
    help. A try that finds no larger model than the best so far ends the retries, and so
    does a first try that registers under a quarter of the views (failing mappings are the
    slowest jobs of a run), except a global mapping that found no model at all.

    ``judge`` (a model -> the share of its sparse points outside the object's outline, or
    None where the views are not cut out) catches a model that registers every view with
    wrong cameras; another seed is tried then, and the most consistent model is kept.
    """
    best: tuple[tuple, dict, float | None] | None = None
    best_n = -1
    for attempt in range(opts.map_attempts):
        out = model_dir / f"attempt{attempt}"
        out.mkdir()
        models = _map(db, images, out, opts, settings, opts.seed + attempt, fixed_intrinsics)
        largest = _largest(models)
        # (the judge may take views out of the model: count them after it)
        outside = judge(largest) if judge is not None and largest is not None else None
        n = largest.num_reg_images() if largest is not None else 0
        wrong = outside is not None and outside > MAX_OUTSIDE_OUTLINE
        logger.info("mapping attempt %d: largest model registers %d of %d images%s",
                    attempt + 1, n, n_images, "" if outside is None else
                    f", {100 * outside:.0f} % of its sparse points outside the outline")
        # An empty try is no better than a wrong model, and neither is a fragment of a few
        # views that fits its outlines (the multi truck's third seed: 2 of 51 views, 3 %):
        # it would be NA. Only a model with half the views or more can displace a wrong one.
        key = (n >= 0.5 * n_images and not wrong, n, -(outside or 0.0))
        if best is None or key > best[0]:
            best = (key, models, outside)
        if wrong:
            # GLOMAP's global positioning starts from random positions and can settle in a
            # folded solution (the demo banana's end-on views mirrored), and incremental
            # mapping can register a view on the wrong side: another seed, not another pass.
            logger.info("mapping attempt %d: the model's cameras contradict the object's "
                        "outline; trying another seed", attempt + 1)
            continue
        if n >= 0.9 * n_images:
            return models, attempt + 1, outside
        if not models and opts.engine == "global":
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
            return best[1], attempt + 1, best[2]
        if attempt > 0 and n <= best_n:
            # another seed found no larger model: the views do not connect (not an unlucky
            # split), and a failing mapping is the slowest job of a run; stop here
            logger.info("mapping attempt %d found no larger model; no further attempts",
                        attempt + 1)
            return best[1], attempt + 1, best[2]
        best_n = max(best_n, n)
    assert best is not None  # map_attempts >= 1
    return best[1], opts.map_attempts, best[2]


class _Stationary(Exception):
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


def _stationary_or_raise(db: Path, settings: _Colmap, max_stationary: float,
                         sampled: int | None = None) -> float | None:
    """The share of ``db``'s verified matches that stand still; raise _Stationary above
    ``max_stationary`` (``sampled``: how many pairs ``db`` holds, when it is a sample)."""
    still = stationary_share(db, settings.verification.stationary_matches_max_error)
    if still is not None and still > max_stationary:
        raise _Stationary(still, sampled)
    return still


# image pairs matched first to tell a stationary set before matching all of its pairs
PROBE_PAIRS = 40


def _probe_stationary(db: Path, names: list[str], settings: _Colmap, max_stationary: float,
                      seconds: dict[str, float]) -> None:
    """Match a sample of the exhaustive pairs and raise _Stationary when their matches already
    stand still beyond ``max_stationary``: a raw turntable set then skips the rest of its
    matching (the demo's 780-1 275 raw pairs against 40). The pairs stay matched."""
    t = time.perf_counter()
    sample = sample_pairs(names, PROBE_PAIRS, settings.verification.ransac.random_seed)
    listing = db.with_name("probe_pairs.txt")
    listing.write_text("".join(f"{a} {b}\n" for a, b in sample))
    _match_guarded(db, "exhaustive", settings, listing)
    try:
        _stationary_or_raise(db, settings, max_stationary, len(sample))
    finally:
        seconds["probe"] = round(time.perf_counter() - t, 3)


class _PhaseError(Exception):
    """pycolmap failed in ``phase`` (the cause is the pycolmap exception)."""

    def __init__(self, phase: str) -> None:
        super().__init__(phase)
        self.phase = phase


def _extract_and_match(db: Path, images: Path, names: list[str], settings: _Colmap,
                       matcher: str, single_camera: bool, seconds: dict[str, float],
                       features: Path | None = None, masks: Path | None = None,
                       max_stationary: float = 1.0) -> str:
    """Extract (or take the shared ``features``) and match into ``db`` -> how the features
    came: "own", or "built" / "reused" (the shared ones). Raises _Stationary when a sample
    of the exhaustive pairs stands still beyond ``max_stationary``."""
    t = time.perf_counter()
    logger.info("extracting SIFT features from %d images", len(names))
    try:
        if features is None:
            _extract(db, images, names, settings, single_camera)
            how = "own"
        else:
            how = _shared_features(db, features, images, names, settings, single_camera, masks)
    except (RuntimeError, ValueError) as exc:
        raise _PhaseError("extract") from exc
    seconds["extract"] = round(time.perf_counter() - t, 3)
    t = time.perf_counter()
    logger.info("%s matching (%.1f s extraction)", matcher, seconds["extract"])
    try:
        # COLMAP's pair list is split at spaces: names with one get the check after matching
        if (matcher == "exhaustive" and max_stationary < 1.0
                and not any(" " in name for name in names)):
            _probe_stationary(db, names, settings, max_stationary, seconds)
        _match_guarded(db, matcher, settings)
    except (RuntimeError, ValueError) as exc:
        raise _PhaseError("match") from exc
    seconds["match"] = round(time.perf_counter() - t, 3)
    return how


def _hash_images(images: Path, names: list[str], masks: Path | None = None) -> Any:
    """A sha256 fed with each image's name and bytes (and its mask's bytes)."""
    h = hashlib.sha256()
    for name in names:
        h.update(name.encode() + b"\0" + (images / name).read_bytes())
        if masks is not None:
            h.update((masks / f"{name}.png").read_bytes())
    return h


@contextlib.contextmanager
def _keyed_cache(path: Path, key: str) -> Iterator[bool]:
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


def _features_key(images: Path, names: list[str], settings: _Colmap,
                  single_camera: bool) -> str:
    """What unmasked SIFT features depend on: the image bytes, the reader (its mask folder
    aside) and extraction settings (threads aside), and pycolmap."""
    import pycolmap

    h = _hash_images(images, names)
    used = [settings.reader, settings.extraction]
    h.update(json.dumps([single_camera, pycolmap.__version__,
                         *(_plain_settings(o.todict()) for o in used)], sort_keys=True).encode())
    return h.hexdigest()


def _shared_features(db: Path, features: Path, images: Path, names: list[str],
                     settings: _Colmap, single_camera: bool, masks: Path | None) -> str:
    """Copy the unmasked features of ``features`` to ``db`` (extracting them there first when
    they were made from other inputs), then keep only the keypoints inside ``masks``.
    Returns "reused" or "built"."""
    key = _features_key(images, names, settings, single_camera)
    with _keyed_cache(features, key) as fresh:
        if not fresh:
            unmasked = replace(settings, reader=_without_masks(settings.reader))
            with atomic_path(features) as tmp:
                _extract(tmp, images, names, unmasked, single_camera)
        shutil.copyfile(features, db)
    how = "reused" if fresh else "built"
    if masks is not None:
        kept, total = apply_masks(db, masks)
        logger.info("%s features: %d of %d keypoints lie inside the masks", how, kept, total)
    return how


def _without_masks(reader: Any) -> Any:
    import pycolmap

    # Field by field: a path that was never set reads back as ".", and given back it would
    # name a mask file COLMAP looks for.
    copy = pycolmap.ImageReaderOptions()
    for key, value in reader.todict().items():
        if key != "mask_path" and not (isinstance(value, Path) and str(value) == "."):
            setattr(copy, key, value)
    return copy


def _plain_settings(obj: Any) -> Any:
    """Settings as plain JSON, without those the result does not depend on."""
    if isinstance(obj, dict):
        return {k: _plain_settings(v) for k, v in obj.items()
                if k not in ("num_threads", "mask_path", "gpu_index")}
    return str(obj)


def _database_key(images: Path, names: list[str], masks: Path | None, settings: _Colmap,
                  matcher: str, single_camera: bool) -> str:
    """What the matched database depends on: image and mask bytes, every extraction and
    matching setting (threads aside: the result does not depend on them) and pycolmap."""
    import pycolmap

    h = _hash_images(images, names, masks)

    used = [settings.reader, settings.extraction, settings.matching, settings.verification,
            settings.exhaustive if matcher == "exhaustive" else settings.sequential]
    h.update(json.dumps([matcher, single_camera, masks is not None, pycolmap.__version__,
                         *(_plain_settings(o.todict()) for o in used)], sort_keys=True).encode())
    return h.hexdigest()


def _shared_database(db: Path, shared: Path, images: Path, names: list[str],
                     settings: _Colmap, matcher: str, single_camera: bool,
                     masks: Path | None, seconds: dict[str, float],
                     features: Path | None = None, max_stationary: float = 1.0
                     ) -> tuple[str, str | None]:
    """Copy ``shared`` to ``db`` when it was made from the same inputs, else build it there.

    The runs of one frame set (incremental and global engine) match the same features; a
    lock makes a second run wait for the first instead of extracting and matching again.
    Returns "reused" or "built", and how the features came when it was built (see
    :func:`_extract_and_match`).
    """
    key = _database_key(images, names, masks, settings, matcher, single_camera)
    with _keyed_cache(shared, key) as fresh:
        if fresh:
            t = time.perf_counter()
            shutil.copyfile(shared, db)
            seconds["copy_database"] = round(time.perf_counter() - t, 3)
            logger.info("reusing the matched database %s", shared)
            return "reused", None
        how = _extract_and_match(db, images, names, settings, matcher, single_camera, seconds,
                                 features, masks, max_stationary)
        with atomic_path(shared) as tmp:
            shutil.copyfile(db, tmp)
        return "built", how


def _run_sfm(images: Path, names: list[str], masks: Path | None, work: Path,
             opts: ReconstructOptions, settings: _Colmap, matcher: str,
             fixed_intrinsics: bool, single_camera: bool) -> _Sfm:
    """Extraction, matching and mapping; pycolmap's failures are an NA result, not a crash."""
    db = work / "database.db"
    model_dir = work / "models"
    model_dir.mkdir()
    result = _Sfm(model=None)
    seconds = result.seconds
    try:
        with _quiet_colmap():
            if opts.database is None:
                result.extraction = _extract_and_match(db, images, names, settings, matcher,
                                                       single_camera, seconds, opts.features,
                                                       masks, opts.max_stationary)
                result.features = "built"
            else:
                result.features, result.extraction = _shared_database(
                    db, Path(opts.database), images, names, settings, matcher, single_camera,
                    masks, seconds, opts.features, opts.max_stationary)
            result.stationary_fraction = _stationary_or_raise(db, settings,
                                                              opts.max_stationary)
            t = time.perf_counter()
            logger.info("%s mapping", opts.engine)

            # what the judge changed in each model it saw, by id(model)
            mended: dict[int, _Mended] = {}
            # the keypoints at the cut, the same for every attempt on this database
            near = (cut_keypoints(db, images, opts.cut_margin, opts.cutout().black_threshold)
                    if opts.cut_margin > 0 else None)
            graph = db
            if near is not None and opts.engine == "global":
                graph = work / "view_graph.db"
                result.cut_matches = _view_graph_without_cut(db, graph, near, settings)

            def judge(model: Any) -> float | None:
                done = mended[id(model)] = _Mended()
                if near is not None:
                    # first, so that the outline check sees the model without them
                    done.cut_observations = _adjust_without_cut(model, near, settings)
                check = outline_check(model, images, masks, opts.cutout(),
                                      opts.occluders)
                if check is None:
                    return None
                done.views_dropped = _drop_views_against_outline(model, check.view_shares,
                                                                 settings)
                if done.views_dropped:
                    # bundle adjustment moved the points: check what is left
                    check = outline_check(model, images, masks, opts.cutout(),
                                          opts.occluders)
                if check is None:
                    return None
                done.outside_often = check.outside_often
                return check.outside

            models, result.map_attempts, result.sparse_outside_fraction = _map_with_retries(
                graph, images, model_dir, opts, settings, fixed_intrinsics, len(names), judge)
            seconds["map"] = round(time.perf_counter() - t, 3)
    except _Stationary as exc:
        result.stationary_fraction, result.reason = exc.share, exc.reason()
        return result
    except _PhaseError as exc:
        result.reason = f"{exc.phase} failed: {exc.__cause__}"
        return result
    except (RuntimeError, ValueError) as exc:
        # pycolmap raises RuntimeError on failed geometry; that is an NA result, not a crash
        result.reason = f"map failed: {exc}"
        return result
    if not models:
        if opts.engine == "incremental":
            why = "no initial image pair with enough verified matches: too little texture or overlap?"
        else:
            why = ("too few verified pairs or tracks, or a poor focal-length guess: try "
                   "--intrinsics or --engine incremental")
        result.reason = f"{opts.engine} mapping found no model ({why})"
        return result
    result.model = _largest(models)
    result.n_models = len(models)
    done = mended.get(id(result.model), _Mended())
    result.views_dropped, result.cut_observations = done.views_dropped, done.cut_observations
    result.sparse_outside_often_fraction = often = done.outside_often
    outside = result.sparse_outside_fraction
    if outside is not None and outside > MAX_OUTSIDE_OUTLINE:
        if often is not None and often > MAX_OUTSIDE_OFTEN:
            logger.warning("%.0f %% of the model's sparse points land outside the object's "
                           "outline in some view after %d tries, %.0f %% in several: its "
                           "cameras are probably wrong (try the other engine, or more views "
                           "with `subscene mask --samples`)", 100 * outside,
                           result.map_attempts, 100 * often)
        else:
            logger.info("%.0f %% of the model's sparse points land outside the object's "
                        "outline in some view after %d tries, but only %.0f %% in several: "
                        "the cameras agree with the outlines (points at the cut's edge or an "
                        "occluder's)", 100 * outside, result.map_attempts, 100 * (often or 0))
    logger.info("%d model(s); largest registers %d of %d images (%.1f s mapping)",
                len(models), result.model.num_reg_images(), len(names), seconds["map"])
    return result


# --------------------------------------------------------------------------- dense

def _dense_mode(requested: str) -> str:
    import pycolmap

    if requested == "cuda" and not pycolmap.has_cuda:
        raise ConfigError("--dense cuda needs pycolmap built with CUDA (this one has none); "
                          "use --dense auto, cpu or none")
    if requested == "auto":
        return "cuda" if pycolmap.has_cuda else "cpu"
    return requested


@dataclass
class _Dense:
    """The cloud to write and how it was made (``mode`` none: the sparse points)."""

    xyz: np.ndarray
    rgb: np.ndarray
    mode: str = "none"
    stereo: dict[str, int] | None = None
    error: str | None = None


def _dense_cuda(model_dir: Path, images: Path, masks: Path | None, work: Path
                ) -> tuple[np.ndarray, np.ndarray]:
    """COLMAP patch-match MVS + fusion (needs CUDA; not exercised on the CPU test machines)."""
    import pycolmap

    mvs = work / "mvs"
    pycolmap.undistort_images(mvs, model_dir, images)
    pm = pycolmap.PatchMatchOptions()
    pm.geom_consistency = True
    pycolmap.patch_match_stereo(mvs, options=pm)
    fusion = pycolmap.StereoFusionOptions()
    if masks is not None:
        # undistortion changes the geometry, so masks would need undistorting as well; black
        # pixels (already masked images) carry no photo-consistency anyway
        logger.info("MVS fusion ignores mask_path; masked (black) pixels stay unmatched")
    fused = mvs / "fused"
    fused.mkdir()
    # stereo_fusion returns the fused points as a Reconstruction (and writes it as binary)
    fused_rec = pycolmap.stereo_fusion(fused, mvs, input_type="geometric", options=fusion)
    xyz, rgb, _, _ = points_arrays(fused_rec)
    return xyz, rgb


def _run_dense(mode: str, rec, model_dir: Path, images: Path, masks: Path | None, work: Path,
               opts: ReconstructOptions, sparse: _Dense) -> _Dense:
    """A denser cloud than ``sparse``, or ``sparse`` itself (with the error, if one)."""
    if mode == "cuda":
        try:
            xyz, rgb = _dense_cuda(model_dir, images, masks, work)
            return _Dense(xyz, rgb, "cuda-mvs")
        except Exception as exc:  # noqa: BLE001 - any MVS failure falls back to CPU stereo
            logger.warning("CUDA MVS failed (%s); falling back to CPU stereo", exc)
    try:
        cloud = densify(rec, images, masks, opts.dense_options(), opts.occluders)
    except Exception as exc:  # noqa: BLE001 - the sparse model is still a result worth keeping
        logger.warning("CPU densification failed (%s); cloud.ply is sparse", exc)
        return replace(sparse, error=f"{type(exc).__name__}: {exc}")
    # Points of a consistent model project inside the object in every view; a deformed one
    # (the demo's banana masked global: 95 %) loses most of them here, whatever number of
    # views it registered. (The multi truck's 100 % was its pillar: see --occluders.)
    outside = cloud.n_outside / cloud.n_consistent if cloud.n_consistent else None
    stereo = {"pairs": cloud.n_pairs, "vertical_pairs": cloud.n_vertical,
              "raw_points": cloud.n_raw, "consistent_points": cloud.n_consistent,
              "outside_outline": cloud.n_outside, "outside_fraction": outside}
    if len(cloud.xyz) < len(sparse.xyz):
        logger.warning("CPU densification kept %d consistent points, fewer than the sparse "
                       "model; cloud.ply is sparse", len(cloud.xyz))
        return replace(sparse, stereo=stereo)
    return _Dense(cloud.xyz, cloud.rgb, "cpu-stereo", stereo)


# --------------------------------------------------------------------------- status

@dataclass
class ReconStatus:
    """status.json, written once when the stage ends (every key in docs/contracts.md)."""

    status: str
    """ok, or NA with the reason"""
    reason: str
    engine: str
    matcher: str
    """the matcher used (auto resolved to exhaustive or sequential)"""
    n_images: int
    min_registered: int
    camera_model: str
    intrinsics_fixed: bool
    masks: bool
    threads: int
    options: dict[str, Any]
    """every ReconstructOptions field, as given"""
    database: str | None = None
    """the shared matched database (--database), or null: a private one"""
    features: str | None = None
    """built (extracted and matched here) or reused (from --database); null: SfM did not run"""
    extraction: str | None = None
    """how this run's SIFT features came: own (extracted here), built / reused (the shared
    unmasked features of --features, masked here); null: none extracted here (the matched
    database was reused, or SfM did not run)"""
    n_registered: int = 0
    n_models: int | None = None
    map_attempts: int | None = None
    stationary_fraction: float | None = None
    """share of the verified matches that stand still between their two images (<= 4 px);
    above --max-stationary the set is NA before mapping, told from 40 sampled pairs before
    the rest are matched (exhaustive matching); null: SfM did not run"""
    sparse_outside_fraction: float | None = None
    """share of the model's sparse points that land on background in some view (a correct
    model keeps it near zero), after views_dropped left; null where the views are not cut
    out (raw frames)"""
    sparse_outside_often_fraction: float | None = None
    """the same in at least 5 views (a quarter of the views of a model of fewer than 20, at
    least 2); above 0.15 beside a sparse_outside_fraction above 0.25 the log calls the
    cameras probably wrong; null where the views are not cut out"""
    views_dropped: list[str] = field(default_factory=list)
    """registered views taken out of the model because their pose contradicts their own
    outline (more of the sparse points on background there than 5 % and 4x the median view)"""
    cut_observations: dict[str, int] | None = None
    """{"observations", "points"} taken out of the model's tracks because their keypoints
    lie at the cut (--cut-margin) before it was adjusted again; null: not looked for"""
    cut_matches: dict[str, int] | None = None
    """global mapping: {"matches", "pairs"} of verified matches at the cut left out of the
    view graph before mapping, and the pairs left under the minimum of inliers; null:
    incremental mapping, or not looked for"""
    n_cameras: int | None = None
    n_points_sparse: int = 0
    n_points: int = 0
    """points in cloud.ply"""
    dense: str = "none"
    """cuda-mvs, cpu-stereo or none (cloud.ply is the sparse cloud)"""
    dense_stereo: dict[str, float | None] | None = None
    """CPU stereo: pairs, vertical_pairs, raw_points, consistent_points, outside_outline,
    outside_fraction"""
    dense_error: str | None = None
    intrinsics: dict[str, Any] = field(default_factory=dict)
    mean_reprojection_error: float | None = None
    mean_track_length: float | None = None
    units: str = UNITS_SFM
    seconds: dict[str, float] = field(default_factory=dict)
    """extract, probe, match, copy_database, map, export, densify, total (the steps that ran)"""

    def write(self, path: Path) -> Path:
        return write_json(path, asdict(self))


@dataclass
class ReconResult:
    recon_dir: Path
    status: str
    reason: str
    n_images: int
    n_registered: int
    n_points: int
    dense: str

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def cloud(self) -> Path:
        return self.recon_dir / "cloud.ply"

    @property
    def sparse_ply(self) -> Path:
        return self.recon_dir / "sparse.ply"

    @property
    def sparse(self) -> Path:
        return self.recon_dir / "sparse"

    @property
    def cameras_csv(self) -> Path:
        return self.recon_dir / "cameras.csv"

    @property
    def status_json(self) -> Path:
        return self.recon_dir / "status.json"


def _options_json(opts: ReconstructOptions) -> dict:
    return json_safe({k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(opts).items()})


# --------------------------------------------------------------------------- main

def reconstruct(images: Path, out: Path, options: ReconstructOptions | None = None,
                masks: Path | None = None) -> ReconResult:
    """Reconstruct the images of one subscene into ``out`` (layout in docs/contracts.md)."""
    opts = options or ReconstructOptions()
    images, out = Path(images), Path(out)
    masks = Path(masks) if masks is not None else None
    names = list_images(images)
    if masks is not None:
        check_masks(masks, names)
    if opts.occluders is not None and not Path(opts.occluders).is_file():
        raise InputError(f"occluder image not found: {opts.occluders} (`subscene mask` writes "
                         "occluders.png next to images/; leave --occluders out without one)")
    sizes = image_sizes(images, names)
    single_camera = len(set(sizes.values())) == 1
    camera = None
    if opts.intrinsics is not None:
        if not single_camera:
            raise InputError(f"images in {images} differ in size; --intrinsics needs one size")
        camera = load_intrinsics(Path(opts.intrinsics), *sizes[names[0]])
    elif not single_camera:
        logger.warning("images in %s differ in size: one camera per size", images)
    dense_mode = _dense_mode(opts.dense)
    settings = _colmap_settings(opts, camera, masks)  # bad --colmap-option: fail before work
    n = len(names)
    min_reg = opts.min_registered if opts.min_registered is not None else default_min_registered(n)
    matcher = opts.matcher
    if matcher == "auto":
        matcher = "exhaustive" if n <= opts.exhaustive_max_images else "sequential"
    status = ReconStatus(
        status="NA", reason="", engine=opts.engine, matcher=matcher, n_images=n,
        min_registered=min_reg, camera_model=camera[0] if camera else opts.camera_model,
        intrinsics_fixed=camera is not None, masks=masks is not None, threads=opts.threads,
        options=_options_json(opts),
        database=None if opts.database is None else str(opts.database))
    t_start = time.perf_counter()

    remove_stale_temps(out)
    with atomic_path(out) as tmp:
        tmp.mkdir(parents=True)
        # scratch inside atomic_path's hidden folder: one folder to clean up, whatever happens
        work = tmp.parent / "work"
        work.mkdir()
        (tmp / "sparse").mkdir()
        sfm = _Sfm(model=None)
        if n < min_reg:
            sfm.reason = (f"{n} images, fewer than min_registered={min_reg}: too few views "
                          "to reconstruct")
        else:
            sfm = _run_sfm(images, names, masks, work, opts, settings, matcher,
                           camera is not None, single_camera)
        status.seconds.update(sfm.seconds)
        status.reason, status.n_models, status.map_attempts = (sfm.reason, sfm.n_models,
                                                               sfm.map_attempts)
        status.sparse_outside_fraction = sfm.sparse_outside_fraction
        status.sparse_outside_often_fraction = sfm.sparse_outside_often_fraction
        status.views_dropped = sfm.views_dropped
        status.cut_observations = sfm.cut_observations
        status.cut_matches = sfm.cut_matches
        status.stationary_fraction = sfm.stationary_fraction
        status.features, status.extraction = sfm.features, sfm.extraction
        rec = sfm.model
        if rec is not None:
            t = time.perf_counter()
            rec.write_binary(str(tmp / "sparse"))
            status.n_registered = int(rec.num_reg_images())
            if status.n_registered < min_reg:
                status.reason = (f"registered {status.n_registered} of {n} images, fewer than "
                                 f"min_registered={min_reg}")
            else:
                status.status = "ok"
            status.intrinsics = intrinsics_dict(next(iter(rec.cameras.values())))
            status.n_cameras = int(rec.num_cameras())
            status.mean_reprojection_error = float(rec.compute_mean_reprojection_error())
            status.mean_track_length = float(rec.compute_mean_track_length())
            status.seconds["export"] = round(time.perf_counter() - t, 3)
        if status.status == "ok":
            xyz, rgb, _, _ = points_arrays(rec)
            write_ply(tmp / "sparse.ply", xyz, rgb)
            write_cameras_csv(camera_rows(rec), tmp / "cameras.csv")
            status.n_points_sparse = len(xyz)
            cloud = _Dense(xyz, rgb)
            if dense_mode != "none":
                t = time.perf_counter()
                cloud = _run_dense(dense_mode, rec, tmp / "sparse", images, masks, work, opts,
                                   cloud)
                status.seconds["densify"] = round(time.perf_counter() - t, 3)
            write_ply(tmp / "cloud.ply", cloud.xyz, cloud.rgb)
            status.dense, status.dense_stereo, status.dense_error = (cloud.mode, cloud.stereo,
                                                                     cloud.error)
            status.n_points = len(cloud.xyz)
        else:
            # Downstream rules depend on these files; empty clouds keep the DAG whole while
            # status.json says why there is nothing in them.
            write_ply(tmp / "sparse.ply", np.zeros((0, 3)), np.zeros((0, 3), np.uint8))
            write_ply(tmp / "cloud.ply", np.zeros((0, 3)), np.zeros((0, 3), np.uint8))
            # a partial model stays in sparse/ for inspection, but nothing downstream uses it
            write_cameras_csv([], tmp / "cameras.csv")
            logger.warning("reconstruction of %s is NA: %s", images, status.reason)
        status.seconds["total"] = round(time.perf_counter() - t_start, 3)
        status.write(tmp / "status.json")
    logger.info("reconstruct %s: %s, %d/%d registered, %d points (%s) in %.1f s",
                images, status.status, status.n_registered, n, status.n_points,
                status.dense, status.seconds["total"])
    return ReconResult(recon_dir=out, status=status.status, reason=status.reason,
                       n_images=n, n_registered=status.n_registered,
                       n_points=status.n_points, dense=status.dense)


# --------------------------------------------------------------------------- CLI

def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("images", type=Path, help="folder of images (one subscene)")
    p.add_argument("--out", type=Path, required=True, help="reconstruction folder to write")
    p.add_argument("--masks", type=Path, help="COLMAP masks folder (<image>.png, 0 = ignore)")
    add_options(p, ReconstructOptions)
    p.add_argument("--colmap-option", dest="colmap", action="append", default=[],
                   metavar="SECTION.KEY=VALUE",
                   help="set a pycolmap option over this stage's choice, e.g. "
                        "sift.peak_threshold=0.004 or mapping.mapper.init_min_num_inliers=50 "
                        "(repeat for several); SECTION is one of "
                        + ", ".join(COLMAP_SECTIONS) + "; an unknown key lists the known ones")
    add_options(p, DensifyOptions, group="CPU stereo (--dense cpu)", prefix="dense_")


def run_cli(args: argparse.Namespace) -> int:
    opts = from_args(ReconstructOptions, args, colmap=tuple(args.colmap),
                     densify=from_args(DensifyOptions, args, prefix="dense_"))
    import pycolmap  # noqa: F401 - its import installs glog's SIGTERM handler; ours goes over it

    with exit_on_sigterm():
        result = reconstruct(args.images, args.out, opts, masks=args.masks)
    print(f"{result.status}: {result.n_registered}/{result.n_images} images registered, "
          f"{result.n_points} points ({result.dense}) -> {result.recon_dir}"
          + (f" [{result.reason}]" if result.reason else ""))
    return 0
