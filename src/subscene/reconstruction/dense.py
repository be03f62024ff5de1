"""The denser cloud of a sparse model: COLMAP patch-match MVS where pycolmap has CUDA, else
CPU stereo (:mod:`subscene.reconstruction.stereo`), else the sparse points."""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from subscene.core.colmap_io import points_arrays
from subscene.core.errors import ConfigError
from subscene.reconstruction.options import ReconstructOptions
from subscene.reconstruction.stereo import densify

logger = logging.getLogger(__name__)


def dense_mode(requested: str) -> str:
    import pycolmap

    if requested == "cuda" and not pycolmap.has_cuda:
        raise ConfigError("--dense cuda needs pycolmap built with CUDA (this one has none); "
                          "use --dense auto, cpu or none")
    if requested == "auto":
        return "cuda" if pycolmap.has_cuda else "cpu"
    return requested


@dataclass
class Dense:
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


def run_dense(mode: str, rec, model_dir: Path, images: Path, masks: Path | None, work: Path,
               opts: ReconstructOptions, sparse: Dense) -> Dense:
    """A denser cloud than ``sparse``, or ``sparse`` itself (with the error, if one)."""
    if mode == "cuda":
        try:
            xyz, rgb = _dense_cuda(model_dir, images, masks, work)
            return Dense(xyz, rgb, "cuda-mvs")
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
    return Dense(cloud.xyz, cloud.rgb, "cpu-stereo", stereo)
