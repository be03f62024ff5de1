"""The pycolmap settings of one run: every options object built (and overridden by
``--colmap-option SECTION.KEY=VALUE``) before any work, and how pycolmap is called quietly on
the device it has."""

from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from subscene.core.errors import ConfigError
from subscene.core.options import coerce
from subscene.core.threads import thread_count
from subscene.core.vocab import ENGINES

if TYPE_CHECKING:
    from subscene.reconstruction.options import ReconstructOptions

logger = logging.getLogger(__name__)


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


@dataclass
class ColmapSettings:
    """Every pycolmap options object of one run, built (and overridden) before any work."""

    reader: Any
    extraction: Any
    matching: Any
    verification: Any
    sequential: Any
    exhaustive: Any
    pipeline: Any  # IncrementalPipelineOptions or GlobalPipelineOptions


def colmap_settings(opts: ReconstructOptions, camera: tuple[str, list[float]] | None,
                     masks: Path | None) -> ColmapSettings:
    import pycolmap

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera[0] if camera else opts.camera_model
    if camera:
        reader.camera_params = ",".join(f"{v:.10g}" for v in camera[1])
    if masks is not None:
        reader.mask_path = str(masks)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.use_gpu = pycolmap.has_cuda
    extraction.num_threads = thread_count(opts.threads)
    extraction.sift.max_num_features = opts.max_features or (16384 if masks else 8192)
    if opts.max_image_size:
        extraction.max_image_size = opts.max_image_size
    matching = pycolmap.FeatureMatchingOptions()
    matching.use_gpu = pycolmap.has_cuda
    matching.num_threads = thread_count(opts.threads)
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
    sequential.num_threads = thread_count(opts.threads)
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
    pipeline.num_threads = 1 if opts.engine == "incremental" else thread_count(opts.threads)
    settings = ColmapSettings(reader, extraction, matching, verification, sequential,
                       pycolmap.ExhaustivePairingOptions(), pipeline)
    for item in opts.colmap:
        apply_colmap_option(settings, item, opts.engine)
    return settings


def _option_keys(obj: Any) -> list[str]:
    return sorted(obj.todict()) if hasattr(obj, "todict") else []


def apply_colmap_option(settings: ColmapSettings, text: str, engine: str) -> None:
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



@contextlib.contextmanager
def quiet_colmap() -> Iterator[None]:
    """COLMAP logs every step at INFO to stderr; keep warnings unless we are debugging."""
    import pycolmap

    old = pycolmap.logging.minloglevel
    if not logger.isEnabledFor(logging.DEBUG):
        pycolmap.logging.minloglevel = 1
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = old


def device():
    """CUDA for SIFT where pycolmap has it; the CPU wheels from PyPI do not."""
    import pycolmap

    return pycolmap.Device.cuda if pycolmap.has_cuda else pycolmap.Device.cpu
