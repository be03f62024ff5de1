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
import logging
import math
import time
from dataclasses import dataclass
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
from subscene.core.jsonio import read_json
from subscene.core.options import add_options, from_args
from subscene.core.plyio import write_ply
from subscene.core.vocab import COLMAP_IMAGE_SUFFIXES, VARIANTS
from subscene.reconstruction.dense import Dense, dense_mode, run_dense
from subscene.reconstruction.options import CAMERA_MODELS, DensifyOptions, ReconstructOptions
from subscene.reconstruction.sfm.run import run_sfm
from subscene.reconstruction.sfm.settings import COLMAP_SECTIONS, colmap_settings
from subscene.reconstruction.status import ReconResult, ReconStatus, options_json

__all__ = ["ReconResult", "ReconStatus", "ReconstructOptions", "configure_parser",
           "load_intrinsics", "reconstruct", "run_cli"]

logger = logging.getLogger(__name__)



# --------------------------------------------------------------------------- inputs

def list_images(images: Path) -> list[str]:
    if not images.is_dir():
        raise InputError(f"images folder not found: {images}")
    names = sorted(p.name for p in images.iterdir()
                   if p.is_file() and p.suffix.lower() in COLMAP_IMAGE_SUFFIXES)
    if not names:
        raise InputError(f"no images ({', '.join(COLMAP_IMAGE_SUFFIXES)}) in {images}"
                         " (COLMAP reads no other kind: convert .webp and the like first)")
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



# --------------------------------------------------------------------------- main

@dataclass
class _Plan:
    """What the inputs decided before any work: the images, their camera, the settings."""

    names: list[str]
    single_camera: bool
    camera: tuple[str, list[float]] | None
    dense: str
    settings: Any  # sfm.settings.ColmapSettings
    min_registered: int
    matcher: str


def _plan(images: Path, masks: Path | None, opts: ReconstructOptions) -> _Plan:
    """Check the inputs and settle what the options leave open; raises InputError (bad
    input) or ConfigError (a bad --colmap-option) before any work."""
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
    dense = dense_mode(opts.dense)
    settings = colmap_settings(opts, camera, masks)  # bad --colmap-option: fail before work
    n = len(names)
    min_reg = opts.min_registered if opts.min_registered is not None else default_min_registered(n)
    matcher = opts.matcher
    if matcher == "auto":
        matcher = "exhaustive" if n <= opts.exhaustive_max_images else "sequential"
    return _Plan(names, single_camera, camera, dense, settings, min_reg, matcher)


def _record_model(rec: Any, sparse: Path, status: ReconStatus) -> None:
    """Write the model to ``sparse`` and say in ``status`` what it registers."""
    t = time.perf_counter()
    rec.write_binary(str(sparse))
    status.n_registered = int(rec.num_reg_images())
    n, min_reg = status.n_images, status.min_registered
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


def _write_clouds(rec: Any, tmp: Path, work: Path, images: Path, masks: Path | None,
                  opts: ReconstructOptions, mode: str, status: ReconStatus) -> None:
    """sparse.ply, cameras.csv and cloud.ply (the denser cloud) of a model that is ok."""
    xyz, rgb, _, _ = points_arrays(rec)
    write_ply(tmp / "sparse.ply", xyz, rgb)
    write_cameras_csv(camera_rows(rec), tmp / "cameras.csv")
    status.n_points_sparse = len(xyz)
    cloud = Dense(xyz, rgb)
    if mode != "none":
        t = time.perf_counter()
        cloud = run_dense(mode, rec, tmp / "sparse", images, masks, work, opts, cloud)
        status.seconds["densify"] = round(time.perf_counter() - t, 3)
    write_ply(tmp / "cloud.ply", cloud.xyz, cloud.rgb)
    status.dense, status.dense_stereo, status.dense_error = cloud.mode, cloud.stereo, cloud.error
    status.n_points = len(cloud.xyz)


def _write_empty(tmp: Path) -> None:
    """Downstream rules depend on these files; empty clouds keep the DAG whole while
    status.json says why there is nothing in them."""
    write_ply(tmp / "sparse.ply", np.zeros((0, 3)), np.zeros((0, 3), np.uint8))
    write_ply(tmp / "cloud.ply", np.zeros((0, 3)), np.zeros((0, 3), np.uint8))
    # a partial model stays in sparse/ for inspection, but nothing downstream uses it
    write_cameras_csv([], tmp / "cameras.csv")


def reconstruct(images: Path, out: Path, options: ReconstructOptions | None = None,
                masks: Path | None = None) -> ReconResult:
    """Reconstruct the images of one subscene into ``out`` (layout in docs/contracts.md)."""
    opts = options or ReconstructOptions()
    images, out = Path(images), Path(out)
    masks = Path(masks) if masks is not None else None
    plan = _plan(images, masks, opts)
    n, min_reg, camera = len(plan.names), plan.min_registered, plan.camera
    status = ReconStatus(
        status="NA", reason="", engine=opts.engine, matcher=plan.matcher, n_images=n,
        min_registered=min_reg, camera_model=camera[0] if camera else opts.camera_model,
        intrinsics_fixed=camera is not None, masks=masks is not None, threads=opts.threads,
        options=options_json(opts),
        database=None if opts.database is None else str(opts.database))
    t_start = time.perf_counter()

    remove_stale_temps(out)
    with atomic_path(out) as tmp:
        tmp.mkdir(parents=True)
        # scratch inside atomic_path's hidden folder: one folder to clean up, whatever happens
        work = tmp.parent / "work"
        work.mkdir()
        (tmp / "sparse").mkdir()
        rec = None
        if n < min_reg:
            status.reason = (f"{n} images, fewer than min_registered={min_reg}: too few views "
                             "to reconstruct")
        else:
            rec = run_sfm(images, plan.names, masks, work, opts, plan.settings, plan.matcher,
                          camera is not None, plan.single_camera, status)
        if rec is not None:
            _record_model(rec, tmp / "sparse", status)
        if status.status == "ok":
            _write_clouds(rec, tmp, work, images, masks, opts, plan.dense, status)
        else:
            _write_empty(tmp)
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
    p.add_argument("images", type=Path,
                   help="folder of images (one subscene); with --variant the object's folder "
                        "that `subscene mask` wrote")
    p.add_argument("--out", type=Path, required=True, help="reconstruction folder to write")
    p.add_argument("--variant", choices=tuple(VARIANTS),
                   help="read IMAGES as an object folder of `subscene mask` and take the "
                        "variant's images, masks, occluders and cut from it: "
                        + "; ".join(f"{v.name}: {v.images}/" + (f" + {v.masks}/" if v.masks else "")
                                    + (", cut-out" if v.cut else "") for v in VARIANTS.values()))
    p.add_argument("--masks", type=Path, help="COLMAP masks folder (<image>.png, 0 = ignore)")
    add_options(p, ReconstructOptions)
    p.add_argument("--colmap-option", dest="colmap", action="append", default=[],
                   metavar="SECTION.KEY=VALUE",
                   help="set a pycolmap option over this stage's choice, e.g. "
                        "sift.peak_threshold=0.004 or mapping.mapper.init_min_num_inliers=50 "
                        "(repeat for several); SECTION is one of "
                        + ", ".join(COLMAP_SECTIONS) + "; an unknown key lists the known ones")
    add_options(p, DensifyOptions, group="CPU stereo (--dense cpu)", prefix="dense_")


def variant_inputs(args: argparse.Namespace) -> tuple[Path, Path | None, dict[str, Any]]:
    """(images, masks, option overrides) of the command line: what ``--variant`` reads from
    an object folder, or the images and masks as given. Options given explicitly win."""
    if args.variant is None:
        return args.images, args.masks, {}
    variant, folder = VARIANTS[args.variant], Path(args.images)
    if not folder.is_dir():
        raise InputError(f"object folder not found: {folder} (--variant {variant.name} reads "
                         "the folder `subscene mask` wrote)")
    if args.masks is not None:
        raise ConfigError(f"--masks {args.masks}: --variant {variant.name} names its own masks; "
                          "give one or the other")
    overrides: dict[str, Any] = {}
    if not hasattr(args, "occluders"):
        overrides["occluders"] = variant.occluder_file(folder)
    if not variant.cut and not hasattr(args, "cut_margin"):
        overrides["cut_margin"] = 0.0  # black is the scene's own where nothing was cut out
    return variant.image_dir(folder), variant.mask_dir(folder), overrides


def run_cli(args: argparse.Namespace) -> int:
    images, masks, overrides = variant_inputs(args)
    opts = from_args(ReconstructOptions, args, colmap=tuple(args.colmap),
                     densify=from_args(DensifyOptions, args, prefix="dense_"), **overrides)
    import pycolmap  # noqa: F401 - its import installs glog's SIGTERM handler; ours goes over it

    with exit_on_sigterm():
        result = reconstruct(images, args.out, opts, masks=masks)
    print(f"{result.status}: {result.n_registered}/{result.n_images} images registered, "
          f"{result.n_points} points ({result.dense}) -> {result.recon_dir}"
          + (f" [{result.reason}]" if result.reason else ""))
    return 0
