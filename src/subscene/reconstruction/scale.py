"""``subscene scale``: bring a reconstruction to millimetres from measured pairs (paper §4.2).

Each measured pair is two surface points with a known physical distance, marked (or, for a
generated scene, projected) in several video frames. Both points are triangulated with the
reconstruction's own cameras: undistort each pixel with the image's camera, RANSAC over view
pairs against outlier clicks, linear (DLT) triangulation from the inliers, then Gauss-Newton
on the pixel reprojection error. The scale factor is the mean (or median) over the scale
pairs of ``distance_mm / triangulated distance``; a held-out pair checks it, as the paper
verified its scale "using another set of points".

Pixel positions in measurements.json follow OpenCV's convention (centre of the top-left pixel
at (0, 0)); COLMAP puts it at (0.5, 0.5), hence ``pixel_offset = 0.5`` by default.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from subscene.core.errors import ConfigError, InputError
from subscene.core.jsonio import read_json, write_json
from subscene.core.plyio import read_ply, write_ply

logger = logging.getLogger(__name__)


@dataclass
class ScaleOptions:
    """Scaling settings."""

    object_id: int | None = None
    """use only pairs of this object id (measurements.json ``object_id``); None: all pairs"""
    scale_pairs: tuple[str, ...] | None = None
    """pair names that set the scale; default: every usable pair except the holdout"""
    holdout: tuple[str, ...] | None = None
    """pair names held out to verify the scale; default: the last usable pair (if >= 2)"""
    combine: str = "mean"
    """mean or median of the per-pair factors"""
    pixel_offset: float = 0.5
    """added to measured pixels to reach COLMAP's pixel convention"""
    ransac_px: float = 4.0
    """reprojection error (px) under which a view is an inlier of a triangulation"""
    min_views: int = 2
    """registered views needed to triangulate a point"""
    max_hypotheses: int = 300
    """view pairs tried by RANSAC (all of them when there are fewer)"""
    min_angle_deg: float = 1.0
    """minimum triangulation angle between the inlier rays' extremes"""
    image_name: str = "{frame:06d}.jpg"
    """image name of a video frame in the reconstruction"""
    max_holdout_error_pct: float | None = 5.0
    """reject the scale (status NA) when a held-out pair is off by more than this: the cloud is
    deformed or a pair was mis-measured, and millimetres from it would be wrong; None: keep"""

    def validate(self) -> None:
        if self.combine not in ("mean", "median"):
            raise ConfigError(f"combine must be mean or median, got {self.combine!r}")
        if self.min_views < 2:
            raise ConfigError("min_views must be >= 2 (a point needs two views to triangulate)")


@dataclass
class _View:
    name: str
    cam_from_world: np.ndarray  # 3x4
    camera: object  # pycolmap.Camera
    camera_id: int
    centre: np.ndarray


def load_views(sparse_dir: Path) -> dict[str, _View]:
    """Registered images of a COLMAP model, by image name."""
    import pycolmap

    sparse_dir = Path(sparse_dir)
    if not (sparse_dir / "images.bin").is_file() and not (sparse_dir / "images.txt").is_file():
        raise InputError(f"{sparse_dir}: not a COLMAP model (no images.bin/images.txt); pass the "
                         "reconstruction's sparse/ folder")
    rec = pycolmap.Reconstruction(str(sparse_dir))
    views = {}
    for im in rec.images.values():
        if not im.has_pose:
            continue
        m = np.asarray(im.cam_from_world().matrix(), dtype=np.float64)
        views[im.name] = _View(im.name, m, rec.cameras[im.camera_id], int(im.camera_id),
                               np.asarray(im.projection_center(), dtype=np.float64))
    return views


def _dlt(rays: np.ndarray, mats: np.ndarray) -> np.ndarray:
    """Linear triangulation from normalised image points (n, 2) and [R|t] matrices (n, 3, 4)."""
    a = np.concatenate([rays[:, 0:1] * mats[:, 2] - mats[:, 0], rays[:, 1:2] * mats[:, 2] - mats[:, 1]])
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    _, _, vt = np.linalg.svd(a)
    x = vt[-1]
    return x[:3] / x[3] if abs(x[3]) > 1e-15 else np.full(3, np.nan)


def _reproject(x: np.ndarray, views: list[_View]) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (n, 2) of world point x in each view and its depth in each."""
    mats = np.stack([v.cam_from_world for v in views])
    pc = mats[:, :, :3] @ x + mats[:, :, 3]
    px = np.empty((len(views), 2))
    ids = np.array([v.camera_id for v in views])
    for cid in np.unique(ids):
        idx = np.flatnonzero(ids == cid)
        px[idx] = np.asarray(views[idx[0]].camera.img_from_cam(pc[idx], check_cheirality=False))
    return px, pc[:, 2]


def triangulate(pixels: np.ndarray, views: list[_View], opt: ScaleOptions) -> dict:
    """Robustly triangulate one point seen at ``pixels`` (COLMAP convention) in ``views``."""
    from scipy.optimize import least_squares

    n = len(views)
    if n < opt.min_views:
        return {"ok": False, "reason": f"seen in {n} registered image(s), need {opt.min_views}"}
    rays = np.stack([np.asarray(v.camera.cam_from_img(p[None, :]))[0] for v, p in zip(views, pixels, strict=True)])
    mats = np.stack([v.cam_from_world for v in views])
    best_in, best_err = None, np.inf
    combos = list(itertools.combinations(range(n), 2))
    if len(combos) > opt.max_hypotheses:
        pick = np.random.default_rng(0).choice(len(combos), opt.max_hypotheses, replace=False)
        combos = [combos[k] for k in np.sort(pick)]
    for i, j in combos:
        x = _dlt(rays[[i, j]], mats[[i, j]])
        if not np.isfinite(x).all():
            continue
        px, depth = _reproject(x, views)
        err = np.linalg.norm(px - pixels, axis=1)
        inl = (err < opt.ransac_px) & (depth > 0)
        score = err[inl].sum() if inl.any() else np.inf
        if best_in is None or inl.sum() > best_in.sum() or (inl.sum() == best_in.sum() and score < best_err):
            best_in, best_err = inl, score
    if best_in is None or best_in.sum() < opt.min_views:
        return {"ok": False, "reason": f"no {opt.min_views} of {n} views agree within {opt.ransac_px} px"}
    idx = np.flatnonzero(best_in)
    sel = [views[k] for k in idx]
    x0 = _dlt(rays[idx], mats[idx])

    def resid(x: np.ndarray) -> np.ndarray:
        return (_reproject(x, sel)[0] - pixels[idx]).ravel()

    x = least_squares(resid, x0, method="lm").x if len(idx) >= 2 else x0
    px, depth = _reproject(x, sel)
    err = np.linalg.norm(px - pixels[idx], axis=1)
    dirs = np.stack([v.centre for v in sel]) - x
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    angle = float(np.degrees(np.arccos(np.clip((dirs @ dirs.T).min(), -1, 1))))
    if angle < opt.min_angle_deg:
        return {"ok": False, "reason": f"triangulation angle {angle:.2f} deg < {opt.min_angle_deg}"}
    if (depth <= 0).any():
        return {"ok": False, "reason": "triangulated point is behind a camera"}
    return {"ok": True, "xyz": x, "n_views": int(len(idx)), "n_obs": n,
            "reproj_px": float(np.sqrt((err**2).mean())), "angle_deg": angle}


def load_pairs(measurements: Path, object_id: int | None) -> tuple[list[dict], str]:
    measurements = Path(measurements)
    data = read_json(measurements, "measurements file")
    pairs = data.get("pairs")
    if not isinstance(pairs, list):
        raise InputError(f"{measurements}: no 'pairs' list (see docs/contracts.md)")
    for p in pairs:
        for key in ("name", "distance_mm", "observations"):
            if key not in p:
                raise InputError(f"{measurements}: pair {p.get('name', '?')!r} lacks {key!r}")
    if object_id is not None:
        pairs = [p for p in pairs if int(p.get("object_id", -1)) == int(object_id)]
    return pairs, str(data.get("units", "mm"))


def measure_pair(pair: dict, views: dict[str, _View], opt: ScaleOptions) -> dict:
    """Triangulate both points of a pair -> SfM-unit distance and diagnostics."""
    out: dict = {"name": pair["name"], "true_mm": float(pair["distance_mm"])}
    obs = [o for o in pair["observations"] if opt.image_name.format(frame=int(o["frame"])) in views]
    out["n_observations"] = len(pair["observations"])
    if len(obs) < opt.min_views:
        out.update(ok=False, reason=f"both points visible in {len(obs)} registered image(s) "
                   f"(of {len(pair['observations'])} observations), need {opt.min_views}")
        return out
    vs = [views[opt.image_name.format(frame=int(o["frame"]))] for o in obs]
    pts = {}
    for key in ("p1", "p2"):
        pix = np.array([o[f"{key}_px"] for o in obs], dtype=np.float64) + opt.pixel_offset
        res = triangulate(pix, vs, opt)
        if not res["ok"]:
            out.update(ok=False, reason=f"{key}: {res['reason']}")
            return out
        pts[key] = res
    d = float(np.linalg.norm(pts["p1"]["xyz"] - pts["p2"]["xyz"]))
    if d <= 0:
        out.update(ok=False, reason="both points triangulate to the same position")
        return out
    out.update(ok=True, reason="", sfm_distance=d,
               n_views=min(pts["p1"]["n_views"], pts["p2"]["n_views"]),
               reproj_px=max(pts["p1"]["reproj_px"], pts["p2"]["reproj_px"]),
               p1_sfm=pts["p1"]["xyz"].tolist(), p2_sfm=pts["p2"]["xyz"].tolist())
    return out


def compute_scale(sparse_dir: Path, measurements: Path, options: ScaleOptions | None = None) -> dict:
    """Scale report (see module doc); ``scale_factor`` is None when no pair could be used."""
    opt = options or ScaleOptions()
    opt.validate()
    pairs, units = load_pairs(measurements, opt.object_id)
    report: dict = {"status": "NA", "reason": "", "units": "mm", "measurement_units": units,
                    "scale_factor": None, "combine": opt.combine, "pairs": [],
                    "holdout_error_mm": None, "holdout_error_pct": None}
    if not pairs:
        report["reason"] = (f"{measurements}: no pairs"
                            + (f" for object_id {opt.object_id}" if opt.object_id is not None else ""))
        return report
    names = [p["name"] for p in pairs]
    for sel in (opt.scale_pairs or ()), (opt.holdout or ()):
        missing = [s for s in sel if s not in names]
        if missing:
            raise ConfigError(f"{measurements}: no pair named {missing} (pairs: {names})")
    views = load_views(sparse_dir)
    measured = [measure_pair(p, views, opt) for p in pairs]
    usable = [m["name"] for m in measured if m["ok"]]
    if opt.holdout is not None:
        holdout = list(opt.holdout)
    elif opt.scale_pairs is not None:
        holdout = [n for n in usable if n not in opt.scale_pairs]
    else:
        holdout = [usable[-1]] if len(usable) >= 2 else []
    scale_names = list(opt.scale_pairs) if opt.scale_pairs is not None else [
        n for n in usable if n not in holdout]
    factors = []
    for m in measured:
        m["used_for"] = "scale" if m["name"] in scale_names else (
            "holdout" if m["name"] in holdout else ("unused" if m["ok"] else "skipped"))
        if m["ok"] and m["used_for"] == "scale":
            factors.append(m["true_mm"] / m["sfm_distance"])
    for m in measured:
        if not m["ok"]:
            logger.warning("scale: pair %s skipped: %s", m["name"], m["reason"])
    if not factors:
        report["pairs"] = measured
        report["reason"] = "no usable scale pair: " + "; ".join(
            f"{m['name']}: {m['reason']}" for m in measured if not m["ok"]) if measured else "no pairs"
        return report
    s = float(np.mean(factors) if opt.combine == "mean" else np.median(factors))
    for m in measured:
        if m["ok"]:
            m["measured_mm"] = s * m["sfm_distance"]
            m["error_mm"] = m["measured_mm"] - m["true_mm"]
            m["error_pct"] = 100 * m["error_mm"] / m["true_mm"]
    held = [m for m in measured if m["used_for"] == "holdout" and m["ok"]]
    if held:
        report["holdout_error_mm"] = float(np.mean([abs(m["error_mm"]) for m in held]))
        report["holdout_error_pct"] = float(np.mean([abs(m["error_pct"]) for m in held]))
    report.update(status="ok", scale_factor=s, pairs=measured,
                  n_scale_pairs=len(factors), n_holdout_pairs=len(held),
                  factor_spread_pct=float(100 * (max(factors) - min(factors)) / s))
    if not held:
        report["reason"] = "no held-out pair to verify the scale"
    limit = opt.max_holdout_error_pct
    if held and limit is not None and report["holdout_error_pct"] > limit:
        worst = max(held, key=lambda m: abs(m["error_pct"]))
        report.update(status="NA", reason=(
            f"scale failed verification: held-out pair {worst['name']} measures "
            f"{worst['measured_mm']:.2f} mm, true {worst['true_mm']:.2f} mm "
            f"({worst['error_pct']:+.1f}%, limit {limit:g}%): the cloud is deformed or a pair "
            "was mis-measured"))
    return report


def scale_cameras(cameras_csv: Path, factor: float):
    """The reconstruction's camera table with positions and translations in mm."""
    import pandas as pd

    df = pd.read_csv(cameras_csv)
    for c in ("tx", "ty", "tz", "cx_world", "cy_world", "cz_world"):
        if c in df.columns:
            df[c] = df[c] * factor
    return df


def scale_cloud(
    cloud: Path, sparse_dir: Path, measurements: Path | None, out: Path, report: Path,
    options: ScaleOptions | None = None, recon_status: Path | None = None,
) -> tuple[Path | None, Path]:
    """Write the scaled cloud and the scale report.

    Without a scale (status NA) the cloud written has no points: the files between stages
    always exist, and every later stage reads the NA from the report or the empty cloud.
    """
    sparse_dir = Path(sparse_dir)
    recon = json.loads(Path(recon_status).read_text()) if recon_status else {"status": "ok"}
    if recon.get("status") != "ok":
        rep = {"status": "NA", "units": "SfM units",
               "reason": f"reconstruction NA: {recon.get('reason', 'unknown')}"}
    elif measurements is None:
        rep = {"status": "NA", "units": "SfM units",
               "reason": "no measured pairs for this video (sample sheet column 'measurements')"}
    elif sparse_dir.is_dir() and not any(sparse_dir.iterdir()):
        # reconstruct leaves an empty model folder when SfM failed (its status.json says why).
        rep = {"status": "NA", "units": "mm",
               "reason": f"no reconstruction to scale ({sparse_dir} is empty: SfM failed)"}
    else:
        rep = compute_scale(sparse_dir, measurements, options)
    rep = {"cloud": str(cloud), "sparse": str(sparse_dir), **rep}
    written = None
    if rep["status"] == "ok":
        xyz, rgb = read_ply(cloud)
        write_ply(out, xyz * rep["scale_factor"], rgb)
        rep["scaled_cloud"] = str(out)
        written = Path(out)
        logger.info("scale: factor %.6g from %d pair(s), holdout error %s mm", rep["scale_factor"],
                    rep["n_scale_pairs"], rep["holdout_error_mm"])
    else:
        write_ply(out, np.zeros((0, 3)))
        logger.warning("scale: NA (%s); the scaled cloud is empty", rep["reason"])
    write_json(report, rep)
    return written, Path(report)


def _names(s: str | None) -> tuple[str, ...] | None:
    return None if s is None else tuple(x.strip() for x in s.split(",") if x.strip())


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("cloud", type=Path, help="cloud in SfM units (PLY)")
    p.add_argument("--model", type=Path, required=True, help="COLMAP sparse model folder")
    p.add_argument("--measurements", type=lambda v: Path(v) if v else None, default=None,
                   help="measurements.json (without it the report is NA: no scale)")
    p.add_argument("--out", type=Path, required=True, help="scaled cloud to write (PLY, mm)")
    p.add_argument("--report", type=Path, required=True, help="scale report JSON to write")
    p.add_argument("--object-id", type=int, help="use only pairs of this object id")
    p.add_argument("--recon-status", type=Path, default=None,
                   help="reconstruct's status.json: an NA reconstruction gives an NA scale")
    p.add_argument("--scale-pairs", help="comma-separated pair names that set the scale")
    p.add_argument("--holdout", help="comma-separated pair names held out for verification")
    p.add_argument("--combine", choices=("mean", "median"), default="mean")
    p.add_argument("--pixel-offset", type=float, default=0.5,
                   help="added to measured pixels (0.5: OpenCV -> COLMAP convention; 0 if the "
                        "pixels already follow COLMAP's)")
    p.add_argument("--ransac-px", type=float, default=4.0, help="inlier reprojection error (px)")
    p.add_argument("--max-holdout-error", type=float, default=ScaleOptions.max_holdout_error_pct,
                   help="held-out error (%%) above which the scale is rejected as NA "
                        "(default %(default)s; negative: never reject)")


def run_cli(args: argparse.Namespace) -> int:
    opt = ScaleOptions(object_id=args.object_id, scale_pairs=_names(args.scale_pairs),
                       holdout=_names(args.holdout), combine=args.combine,
                       pixel_offset=args.pixel_offset, ransac_px=args.ransac_px,
                       max_holdout_error_pct=(None if args.max_holdout_error < 0
                                              else args.max_holdout_error))
    scale_cloud(args.cloud, args.model, args.measurements, args.out, args.report, opt,
                recon_status=args.recon_status)
    return 0
