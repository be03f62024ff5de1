"""``subscene reconstruct``: structure from motion of one subscene with pycolmap (CPU).

SIFT features → exhaustive or sequential matching → incremental (COLMAP) or global (GLOMAP)
mapping → the largest model, its sparse cloud, a camera table, a status report, and a denser
cloud (COLMAP MVS where pycolmap has CUDA, else :mod:`subscene.reconstruction.densify`).

SfM failing on a subscene is a result, not an error: it is recorded as ``status: NA`` with the
reason, so the workflow carries on with the other objects. Bad input (no images, a missing
mask) raises :class:`~subscene.core.errors.InputError`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import tempfile
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from subscene.core.atomic import atomic_path
from subscene.core.colmap_io import (
    camera_rows,
    intrinsics_dict,
    param_names,
    points_arrays,
    write_cameras_csv,
)
from subscene.core.errors import ConfigError, InputError
from subscene.core.jsonio import read_json
from subscene.core.plyio import write_ply
from subscene.reconstruction.densify import DensifyOptions, densify

logger = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp")
ENGINES = ("incremental", "global")
MATCHERS = ("auto", "exhaustive", "sequential")
DENSE_MODES = ("auto", "cuda", "cpu", "none")
CAMERA_MODELS = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV")


@dataclass
class ReconstructOptions:
    """How to reconstruct one subscene."""

    engine: str = "incremental"
    """mapping engine: 'incremental' (COLMAP) or 'global' (GLOMAP)"""
    matcher: str = "auto"
    """'exhaustive', 'sequential' (video order, by file name), or 'auto': exhaustive up to
    exhaustive_max_images images, sequential beyond"""
    exhaustive_max_images: int = 60
    """with matcher 'auto', the largest set matched exhaustively (a 360° turntable video needs
    its last frames matched to its first, which sequential matching without a vocabulary tree
    does not do)"""
    sequential_overlap: int = 10
    """sequential matching: each image is matched to this many following images, plus images
    at quadratic offsets (1, 2, 4, 8, ...)"""
    filter_stationary: bool = False
    """drop matches that do not move between two images (COLMAP's filter_stationary_matches;
    off by default, like the SfM defaults the paper used): with a fixed camera (turntable),
    background left inside the object's box stays put while the object turns, and those
    matches tie the object's motion to the background"""
    camera_model: str = "SIMPLE_RADIAL"
    """COLMAP camera model, one camera shared by all images; focal length and distortion are
    estimated (unknown intrinsics, as in the paper)"""
    intrinsics: Path | None = None
    """camera.json ({"model", "width", "height", "fx", "fy", "cx", "cy"}, optional
    "pixel_convention": "opencv" (default, as `subscene synth` writes) or "colmap") with known
    intrinsics, kept fixed in bundle adjustment; rescaled when the images are a resized copy"""
    max_features: int | None = None
    """SIFT features per image; default 8192, or 16384 with masks (COLMAP caps features
    before it applies the mask)"""
    max_image_size: int | None = None
    """downscale images for feature extraction to this longest side (keypoints stay in
    full-resolution pixels)"""
    dense: str = "auto"
    """'cuda' (COLMAP patch-match MVS), 'cpu' (rectified stereo pairs, subscene.reconstruction.densify),
    'none', or 'auto' (cuda when pycolmap has it, else cpu)"""
    min_registered: int | None = None
    """fewest registered images for status ok; default max(5, half the images)"""
    max_map_seconds: int | None = None
    """stop incremental mapping after this long and keep what it has (a struggling mapper on
    a bad subscene can take many minutes); None = no limit"""
    num_threads: int = -1
    seed: int = 0
    map_attempts: int = 3
    """Mapping tries (other seeds) while the largest model registers < 90% of the images."""
    densify: DensifyOptions = field(default_factory=DensifyOptions)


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


def _extract(db: Path, images: Path, names: list[str], masks: Path | None,
             opts: ReconstructOptions, camera: tuple[str, list[float]] | None,
             single_camera: bool) -> None:
    import pycolmap

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera[0] if camera else opts.camera_model
    if camera:
        reader.camera_params = ",".join(f"{v:.10g}" for v in camera[1])
    if masks is not None:
        reader.mask_path = str(masks)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.use_gpu = pycolmap.has_cuda
    extraction.num_threads = opts.num_threads
    extraction.sift.max_num_features = opts.max_features or (16384 if masks else 8192)
    if opts.max_image_size:
        extraction.max_image_size = opts.max_image_size
    mode = pycolmap.CameraMode.SINGLE if single_camera else pycolmap.CameraMode.AUTO
    pycolmap.extract_features(db, images, image_names=names, camera_mode=mode,
                              reader_options=reader, extraction_options=extraction,
                              device=_device())


def _match(db: Path, matcher: str, opts: ReconstructOptions) -> None:
    import pycolmap

    matching = pycolmap.FeatureMatchingOptions()
    matching.use_gpu = pycolmap.has_cuda
    matching.num_threads = opts.num_threads
    verification = pycolmap.TwoViewGeometryOptions()
    verification.ransac.random_seed = opts.seed
    verification.filter_stationary_matches = opts.filter_stationary
    if matcher == "exhaustive":
        pycolmap.match_exhaustive(db, matching_options=matching,
                                  verification_options=verification, device=_device())
    else:
        pairing = pycolmap.SequentialPairingOptions()
        pairing.overlap = opts.sequential_overlap
        pairing.quadratic_overlap = True
        # loop detection needs a vocabulary tree file, which we do not ship
        pairing.loop_detection = False
        pycolmap.match_sequential(db, matching_options=matching, pairing_options=pairing,
                                  verification_options=verification, device=_device())


def _map(db: Path, images: Path, model_dir: Path, opts: ReconstructOptions,
         fixed_intrinsics: bool) -> dict:
    import pycolmap

    pycolmap.set_random_seed(opts.seed)
    if opts.engine == "incremental":
        inc = pycolmap.IncrementalPipelineOptions()
        inc.num_threads = opts.num_threads
        inc.random_seed = opts.seed
        inc.mapper.random_seed = opts.seed
        inc.triangulation.random_seed = opts.seed
        if opts.max_map_seconds:
            inc.max_runtime_seconds = int(math.ceil(opts.max_map_seconds))
        if fixed_intrinsics:
            inc.ba_refine_focal_length = False
            inc.ba_refine_principal_point = False
            inc.ba_refine_extra_params = False
            inc.mapper.abs_pose_refine_focal_length = False
            inc.mapper.abs_pose_refine_extra_params = False
        return pycolmap.incremental_mapping(db, images, model_dir, options=inc)
    glo = pycolmap.GlobalPipelineOptions()
    glo.num_threads = opts.num_threads
    glo.random_seed = opts.seed
    glo.mapper.random_seed = opts.seed
    glo.mapper.global_positioning.use_gpu = pycolmap.has_cuda
    glo.mapper.bundle_adjustment.ceres.use_gpu = pycolmap.has_cuda
    if fixed_intrinsics:
        ba = glo.mapper.bundle_adjustment
        ba.refine_focal_length = False
        ba.refine_principal_point = False
        ba.refine_extra_params = False
    else:
        # GLOMAP relies on focal-length priors; without them, estimate focal lengths from the
        # fundamental matrices first (COLMAP's view_graph_calibrator).
        calib = pycolmap.ViewGraphCalibrationOptions()
        calib.random_seed = opts.seed
        if not pycolmap.calibrate_view_graph(db, calib):
            logger.warning("view-graph calibration failed; global mapping uses default focals")
    return pycolmap.global_mapping(db, images, model_dir, options=glo)


# --------------------------------------------------------------------------- dense

def _dense_mode(requested: str) -> str:
    import pycolmap

    if requested == "cuda" and not pycolmap.has_cuda:
        raise ConfigError("--dense cuda needs pycolmap built with CUDA (this one has none); "
                          "use --dense auto, cpu or none")
    if requested == "auto":
        return "cuda" if pycolmap.has_cuda else "cpu"
    return requested


def _map_with_retries(db: Path, images: Path, model_dir: Path, opts: ReconstructOptions,
                      fixed_intrinsics: bool, n_images: int, status: dict) -> dict:
    """Map again with other seeds while the largest model misses views.

    Incremental mapping on a turntable sometimes splits into two models, and which views it
    keeps depends on RANSAC draws and thread timing; mapping is seconds next to extraction and
    matching, so a few more tries on the same matches are cheap.
    """
    best_models: dict = {}
    best_n = -1
    for attempt in range(max(1, opts.map_attempts)):
        out = model_dir / f"attempt{attempt}"
        out.mkdir()
        models = _map(db, images, out, replace(opts, seed=opts.seed + attempt), fixed_intrinsics)
        n = max((m.num_reg_images() for m in models.values()), default=0)
        logger.info("mapping attempt %d: largest model registers %d of %d images",
                    attempt + 1, n, n_images)
        if n > best_n:
            best_models, best_n = models, n
        if n >= 0.9 * n_images:
            break
    status["map_attempts"] = attempt + 1
    return best_models


def _dense_cuda(model_dir: Path, images: Path, masks: Path | None, work: Path,
                opts: ReconstructOptions) -> tuple[np.ndarray, np.ndarray]:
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


# --------------------------------------------------------------------------- main

def reconstruct(images: Path, out: Path, options: ReconstructOptions | None = None,
                masks: Path | None = None) -> ReconResult:
    """Reconstruct the images of one subscene into ``out`` (layout in docs/contracts.md)."""
    opts = options or ReconstructOptions()
    images, out = Path(images), Path(out)
    masks = Path(masks) if masks is not None else None
    if opts.engine not in ENGINES:
        raise ConfigError(f"engine {opts.engine!r} unknown; use one of {', '.join(ENGINES)}")
    if opts.matcher not in MATCHERS:
        raise ConfigError(f"matcher {opts.matcher!r} unknown; use one of {', '.join(MATCHERS)}")
    if opts.dense not in DENSE_MODES:
        raise ConfigError(f"dense {opts.dense!r} unknown; use one of {', '.join(DENSE_MODES)}")
    if opts.intrinsics is None and opts.camera_model not in CAMERA_MODELS:
        raise ConfigError(f"camera model {opts.camera_model!r} not supported; use one of "
                          f"{', '.join(CAMERA_MODELS)}")
    names = list_images(images)
    if masks is not None:
        check_masks(masks, names)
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
    n = len(names)
    min_reg = opts.min_registered if opts.min_registered is not None else default_min_registered(n)
    matcher = opts.matcher
    if matcher == "auto":
        matcher = "exhaustive" if n <= opts.exhaustive_max_images else "sequential"

    status: dict = {
        "status": "NA", "reason": "", "engine": opts.engine, "matcher": matcher,
        "n_images": n, "n_registered": 0, "min_registered": min_reg, "n_points": 0,
        "n_points_sparse": 0, "dense": "none",
        "camera_model": camera[0] if camera else opts.camera_model,
        "intrinsics_fixed": camera is not None, "intrinsics": {},
        "mean_reprojection_error": None, "mean_track_length": None,
        "masks": masks is not None, "units": "SfM units (arbitrary scale)",
        "seconds": {}, "options": _options_json(opts),
    }
    seconds: dict[str, float] = status["seconds"]
    t_start = time.perf_counter()

    with atomic_path(out) as tmp, tempfile.TemporaryDirectory(
            prefix=".recon-work.", dir=out.parent) as work_str:
        tmp.mkdir(parents=True)
        work = Path(work_str)
        (tmp / "sparse").mkdir()
        rec = None
        if n < min_reg:
            status["reason"] = (f"{n} images, fewer than min_registered={min_reg}: too few "
                                "views to reconstruct")
        else:
            rec = _run_sfm(images, names, masks, work, opts, matcher, camera, single_camera,
                           status, seconds)
        if rec is not None:
            t = time.perf_counter()
            rec.write_binary(str(tmp / "sparse"))
            status["n_registered"] = int(rec.num_reg_images())
            if status["n_registered"] < min_reg:
                status["reason"] = (f"registered {status['n_registered']} of {n} images, fewer "
                                    f"than min_registered={min_reg}")
            else:
                status["status"] = "ok"
            cam = next(iter(rec.cameras.values()))
            status["intrinsics"] = intrinsics_dict(cam)
            status["n_cameras"] = int(rec.num_cameras())
            status["mean_reprojection_error"] = float(rec.compute_mean_reprojection_error())
            status["mean_track_length"] = float(rec.compute_mean_track_length())
            seconds["export"] = round(time.perf_counter() - t, 3)
        if status["status"] == "ok":
            xyz, rgb, _, _ = points_arrays(rec)
            write_ply(tmp / "sparse.ply", xyz, rgb)
            write_cameras_csv(camera_rows(rec), tmp / "cameras.csv")
            status["n_points_sparse"] = len(xyz)
            cloud_xyz, cloud_rgb, dense_used = xyz, rgb, "none"
            if dense_mode != "none":
                t = time.perf_counter()
                dense = _run_dense(dense_mode, rec, tmp / "sparse", images, masks, work, opts,
                                   status)
                seconds["densify"] = round(time.perf_counter() - t, 3)
                if dense is not None:
                    cloud_xyz, cloud_rgb, dense_used = dense
            write_ply(tmp / "cloud.ply", cloud_xyz, cloud_rgb)
            status["dense"] = dense_used
            status["n_points"] = len(cloud_xyz)
        else:
            # Downstream rules depend on these files; empty clouds keep the DAG whole while
            # status.json says why there is nothing in them.
            write_ply(tmp / "sparse.ply", np.zeros((0, 3)), np.zeros((0, 3), np.uint8))
            write_ply(tmp / "cloud.ply", np.zeros((0, 3)), np.zeros((0, 3), np.uint8))
            # a partial model stays in sparse/ for inspection, but nothing downstream uses it
            write_cameras_csv([], tmp / "cameras.csv")
            logger.warning("reconstruction of %s is NA: %s", images, status["reason"])
        seconds["total"] = round(time.perf_counter() - t_start, 3)
        (tmp / "status.json").write_text(json.dumps(status, indent=2) + "\n")
    logger.info("reconstruct %s: %s, %d/%d registered, %d points (%s) in %.1f s",
                images, status["status"], status["n_registered"], n, status["n_points"],
                status["dense"], seconds["total"])
    return ReconResult(recon_dir=out, status=status["status"], reason=status["reason"],
                       n_images=n, n_registered=status["n_registered"],
                       n_points=status["n_points"], dense=status["dense"])


def _run_sfm(images: Path, names: list[str], masks: Path | None, work: Path,
             opts: ReconstructOptions, matcher: str, camera: tuple[str, list[float]] | None,
             single_camera: bool, status: dict, seconds: dict[str, float]):
    """Extraction, matching and mapping; the largest model, or None with status['reason']."""
    db = work / "database.db"
    model_dir = work / "models"
    model_dir.mkdir()
    phase = "extract"
    try:
        with _quiet_colmap():
            t = time.perf_counter()
            logger.info("extracting SIFT features from %d images", len(names))
            _extract(db, images, names, masks, opts, camera, single_camera)
            seconds["extract"] = round(time.perf_counter() - t, 3)
            phase, t = "match", time.perf_counter()
            logger.info("%s matching (%.1f s extraction)", matcher, seconds["extract"])
            _match(db, matcher, opts)
            seconds["match"] = round(time.perf_counter() - t, 3)
            phase, t = "map", time.perf_counter()
            logger.info("%s mapping (%.1f s matching)", opts.engine, seconds["match"])
            models = _map_with_retries(db, images, model_dir, opts, camera is not None,
                                       len(names), status)
            seconds["map"] = round(time.perf_counter() - t, 3)
    except (RuntimeError, ValueError) as exc:
        # pycolmap raises RuntimeError on failed geometry; that is an NA result, not a crash
        status["reason"] = f"{phase} failed: {exc}"
        return None
    if not models:
        if opts.engine == "incremental":
            why = "no initial image pair with enough verified matches: too little texture or overlap?"
        else:
            why = ("too few verified pairs or tracks, or a poor focal-length guess: try "
                   "--intrinsics or --engine incremental")
        status["reason"] = f"{opts.engine} mapping found no model ({why})"
        return None
    best = max(models.values(), key=lambda r: (r.num_reg_images(), r.num_points3D()))
    logger.info("%d model(s); largest registers %d of %d images (%.1f s mapping)",
                len(models), best.num_reg_images(), len(names), seconds["map"])
    status["n_models"] = len(models)
    return best


def _run_dense(mode: str, rec, model_dir: Path, images: Path, masks: Path | None, work: Path,
               opts: ReconstructOptions, status: dict
               ) -> tuple[np.ndarray, np.ndarray, str] | None:
    if mode == "cuda":
        try:
            xyz, rgb = _dense_cuda(model_dir, images, masks, work, opts)
            return xyz, rgb, "cuda-mvs"
        except Exception as exc:  # noqa: BLE001 - any MVS failure falls back to CPU stereo
            logger.warning("CUDA MVS failed (%s); falling back to CPU stereo", exc)
    try:
        cloud = densify(rec, images, masks, opts.densify)
    except Exception as exc:  # noqa: BLE001 - the sparse model is still a result worth keeping
        logger.warning("CPU densification failed (%s); cloud.ply is sparse", exc)
        status["dense_error"] = f"{type(exc).__name__}: {exc}"
        return None
    status["dense_stereo"] = {"pairs": cloud.n_pairs, "vertical_pairs": cloud.n_vertical,
                              "raw_points": cloud.n_raw}
    if len(cloud.xyz) < status.get("n_points_sparse", 0):
        logger.warning("CPU densification kept %d consistent points, fewer than the sparse "
                       "model; cloud.ply is sparse", len(cloud.xyz))
        return None
    return cloud.xyz, cloud.rgb, "cpu-stereo"


def _options_json(opts: ReconstructOptions) -> dict:
    d = asdict(opts)
    d["intrinsics"] = str(opts.intrinsics) if opts.intrinsics else None
    return d


# --------------------------------------------------------------------------- CLI

def configure_parser(p: argparse.ArgumentParser) -> None:
    d = ReconstructOptions()
    p.add_argument("images", type=Path, help="folder of images (one subscene)")
    p.add_argument("--out", type=Path, required=True, help="reconstruction folder to write")
    p.add_argument("--masks", type=Path, help="COLMAP masks folder (<image>.png, 0 = ignore)")
    p.add_argument("--engine", choices=ENGINES, default=d.engine,
                   help="incremental (COLMAP) or global (GLOMAP) mapping (default %(default)s)")
    p.add_argument("--matcher", choices=MATCHERS, default=d.matcher,
                   help="auto: exhaustive up to --exhaustive-max-images, else sequential "
                        "(default %(default)s)")
    p.add_argument("--exhaustive-max-images", type=int, default=d.exhaustive_max_images,
                   help="with --matcher auto, the largest set matched exhaustively "
                        "(default %(default)s)")
    p.add_argument("--overlap", type=int, default=d.sequential_overlap,
                   help="sequential matching overlap (default %(default)s)")
    p.add_argument("--filter-stationary", action="store_true",
                   help="drop matches that do not move between images (static background "
                        "seen by a fixed camera)")
    p.add_argument("--camera-model", choices=CAMERA_MODELS, default=d.camera_model,
                   help="camera model with estimated intrinsics (default %(default)s)")
    p.add_argument("--intrinsics", type=Path,
                   help="camera.json with known intrinsics, kept fixed in bundle adjustment")
    p.add_argument("--max-features", type=int,
                   help="SIFT features per image (default 8192; 16384 with --masks)")
    p.add_argument("--max-image-size", type=int, help="downscale for feature extraction")
    p.add_argument("--dense", choices=DENSE_MODES, default=d.dense,
                   help="densification: cuda MVS, cpu stereo, none, or auto (default %(default)s)")
    p.add_argument("--min-registered", type=int,
                   help="fewest registered images for status ok (default max(5, half))")
    p.add_argument("--max-map-seconds", type=int,
                   help="time limit for incremental mapping (keeps the model so far)")
    p.add_argument("--threads", type=int, default=d.num_threads, help="-1 = all cores")
    p.add_argument("--dense-max-size", type=int, default=d.densify.max_image_size,
                   help="CPU stereo: longest image side matched (default %(default)s)")
    p.add_argument("--seed", type=int, default=d.seed, help="random seed (default %(default)s)")


def run_cli(args: argparse.Namespace) -> int:
    opts = ReconstructOptions(
        engine=args.engine, matcher=args.matcher,
        exhaustive_max_images=args.exhaustive_max_images, sequential_overlap=args.overlap,
        filter_stationary=args.filter_stationary,
        camera_model=args.camera_model, intrinsics=args.intrinsics,
        max_features=args.max_features, max_image_size=args.max_image_size, dense=args.dense,
        min_registered=args.min_registered, max_map_seconds=args.max_map_seconds,
        num_threads=args.threads, seed=args.seed,
        densify=DensifyOptions(max_image_size=args.dense_max_size))
    result = reconstruct(args.images, args.out, opts, masks=args.masks)
    print(f"{result.status}: {result.n_registered}/{result.n_images} images registered, "
          f"{result.n_points} points ({result.dense}) -> {result.recon_dir}"
          + (f" [{result.reason}]" if result.reason else ""))
    return 0
