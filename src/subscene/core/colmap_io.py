"""Read a pycolmap reconstruction into plain arrays and tables (cameras.csv, intrinsics, points).

Other stages (scale, evaluate, reports) only need these tables, so they never import pycolmap.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from subscene.core.atomic import atomic_path
from subscene.core.errors import InputError

# COLMAP's parameter names per camera model, in the order of ``Camera.params``; the names are
# what status.json and cameras.csv report.
COLMAP_PARAMS: dict[str, tuple[str, ...]] = {
    "SIMPLE_PINHOLE": ("f", "cx", "cy"),
    "PINHOLE": ("fx", "fy", "cx", "cy"),
    "SIMPLE_RADIAL": ("f", "cx", "cy", "k1"),
    "RADIAL": ("f", "cx", "cy", "k1", "k2"),
    "OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"),
    "FULL_OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
    "SIMPLE_RADIAL_FISHEYE": ("f", "cx", "cy", "k1"),
    "RADIAL_FISHEYE": ("f", "cx", "cy", "k1", "k2"),
    "OPENCV_FISHEYE": ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"),
}
# The widest parameter list decides how many ``param<i>`` columns cameras.csv carries.
_MAX_PARAMS = 12


def param_names(model: str, n_params: int) -> tuple[str, ...]:
    names = COLMAP_PARAMS.get(model)
    if names is None or len(names) != n_params:
        return tuple(f"param{i}" for i in range(n_params))
    return names


def intrinsics_dict(camera) -> dict[str, float | str | int]:
    """{'model', 'width', 'height', <param name>: value} for a pycolmap.Camera."""
    model = camera.model.name
    params = [float(v) for v in camera.params]
    out: dict[str, float | str | int] = {
        "model": model, "width": int(camera.width), "height": int(camera.height)}
    out.update(dict(zip(param_names(model, len(params)), params, strict=True)))
    return out


@dataclass
class PinholeDistortion:
    """A camera as OpenCV wants it: 3x3 K and distortion (k1, k2, p1, p2, k3)."""

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int


def opencv_camera(camera) -> PinholeDistortion:
    """Convert a COLMAP camera of the pinhole/radial/OpenCV family to OpenCV's K + distortion."""
    model = camera.model.name
    p = [float(v) for v in camera.params]
    dist = np.zeros(5)
    if model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"):
        fx = fy = p[0]
        cx, cy = p[1], p[2]
        if model == "SIMPLE_RADIAL":
            dist[0] = p[3]
        elif model == "RADIAL":
            dist[0], dist[1] = p[3], p[4]
    elif model in ("PINHOLE", "OPENCV", "FULL_OPENCV"):
        fx, fy, cx, cy = p[:4]
        if model == "OPENCV":
            dist[:4] = p[4:8]
        elif model == "FULL_OPENCV":
            # OpenCV's rational model: k1 k2 p1 p2 k3 k4 k5 k6
            dist = np.array(p[4:12])
    else:
        raise InputError(
            f"camera model {model} has no OpenCV equivalent here; reconstruct with "
            "--camera-model SIMPLE_RADIAL, RADIAL, PINHOLE or OPENCV")
    # COLMAP puts pixel centres at +0.5; OpenCV at integers.
    K = np.array([[fx, 0.0, cx - 0.5], [0.0, fy, cy - 0.5], [0.0, 0.0, 1.0]])
    return PinholeDistortion(K=K, dist=dist, width=int(camera.width), height=int(camera.height))


def camera_rows(rec) -> list[dict[str, object]]:
    """One row per registered image, sorted by name (the columns of cameras.csv)."""
    rows = []
    for image_id in rec.reg_image_ids():
        image = rec.images[image_id]
        cam = rec.cameras[image.camera_id]
        pose = image.cam_from_world()
        qx, qy, qz, qw = (float(v) for v in pose.rotation.quat)
        tx, ty, tz = (float(v) for v in pose.translation)
        cx, cy, cz = (float(v) for v in image.projection_center())
        row: dict[str, object] = {
            "image": image.name, "camera_id": int(image.camera_id), "model": cam.model.name,
            "width": int(cam.width), "height": int(cam.height)}
        params = [float(v) for v in cam.params]
        for i in range(_MAX_PARAMS):
            row[f"param{i}"] = params[i] if i < len(params) else ""
        row.update({"qw": qw, "qx": qx, "qy": qy, "qz": qz, "tx": tx, "ty": ty, "tz": tz,
                    "cx_world": cx, "cy_world": cy, "cz_world": cz})
        rows.append(row)
    rows.sort(key=lambda r: str(r["image"]))
    return rows


CAMERA_COLUMNS = (
    ["image", "camera_id", "model", "width", "height"]
    + [f"param{i}" for i in range(_MAX_PARAMS)]
    + ["qw", "qx", "qy", "qz", "tx", "ty", "tz", "cx_world", "cy_world", "cz_world"])


def write_cameras_csv(rows: list[dict[str, object]], path: Path) -> Path:
    """cameras.csv: pose = cam_from_world (COLMAP convention), centre = camera centre in world."""
    with atomic_path(path) as tmp, tmp.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CAMERA_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    return path


def points_arrays(rec) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(xyz (N,3) float64, rgb (N,3) uint8, error (N,), track length (N,)) of a model's points."""
    pts = list(rec.points3D.values())
    if not pts:
        return (np.zeros((0, 3)), np.zeros((0, 3), np.uint8), np.zeros(0), np.zeros(0, int))
    xyz = np.array([p.xyz for p in pts], dtype=np.float64)
    rgb = np.array([p.color for p in pts], dtype=np.uint8)
    err = np.array([p.error for p in pts], dtype=np.float64)
    tl = np.array([p.track.length() for p in pts], dtype=int)
    return xyz, rgb, err, tl


def read_model(path: str | Path):
    """Load a COLMAP model folder (binary or text) as pycolmap.Reconstruction."""
    import pycolmap

    path = Path(path)
    if not (path / "cameras.bin").is_file() and not (path / "cameras.txt").is_file():
        raise InputError(f"no COLMAP model in {path} (expected cameras.bin, images.bin, "
                         "points3D.bin); run `subscene reconstruct` first")
    return pycolmap.Reconstruction(str(path))


def read_status(recon_dir: str | Path) -> dict:
    path = Path(recon_dir) / "status.json"
    if not path.is_file():
        raise InputError(f"{path} not found; run `subscene reconstruct` for this folder first")
    return json.loads(path.read_text())


def project_points(xyz: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray,
                   dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel positions (N, 2) and camera depths (N,) of world points, OpenCV's camera model
    (distortion k1 k2 p1 p2 [k3 [k4 k5 k6]]) in numpy: ``cv2.projectPoints`` took 0.66 s
    per million points, eight times as long, and the outline check projects every dense point
    into every view. Points at or behind the camera get NaN pixels."""
    Xc = np.asarray(xyz, dtype=np.float64) @ np.asarray(R, dtype=np.float64).T + t
    z = Xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(z > 1e-12, 1.0 / z, np.nan)
    x, y = Xc[:, 0] * inv, Xc[:, 1] * inv
    d = np.zeros(8)
    d[: min(len(dist), 8)] = np.asarray(dist, dtype=np.float64).ravel()[:8]
    if d.any():
        k1, k2, p1, p2, k3, k4, k5, k6 = d
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xy2 = 2 * x * y
        x, y = (x * radial + p1 * xy2 + p2 * (r2 + 2 * x * x),
                y * radial + p1 * (r2 + 2 * y * y) + p2 * xy2)
    uv = np.column_stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]])
    return uv, z
