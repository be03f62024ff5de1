"""A box on a turntable plate, rendered with exact geometry: a tiny SfM scene whose true
surface and camera poses are known (the reconstruction tests' scene)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np

BOX = (70.0, 40.0, 30.0)  # mm, L x W x H, origin at the bottom centre, z up
PLATE = 150.0  # mm, square turntable top under the box


def texture(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    img = np.zeros((size, size, 3), np.float32)
    for cell in (4, 8, 16, 32):
        n = rng.random((size // cell + 1, size // cell + 1, 3)).astype(np.float32)
        img += cv2.resize(n, (size, size), interpolation=cv2.INTER_CUBIC)[:size, :size]
    img = ((img - img.min()) / (img.max() - img.min()) * 200 + 40).astype(np.uint8)
    for _ in range(60):
        colour = tuple(int(v) for v in rng.integers(0, 256, 3))
        centre = tuple(int(v) for v in rng.integers(0, size, 2))
        cv2.circle(img, centre, int(rng.integers(2, 14)), colour, -1)
    return img


def _faces() -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Planar faces as (corner, edge u, edge v): the plate first, then the box."""
    L, W, H = BOX
    P = PLATE / 2
    a = np.array
    return [
        (a([-P, P, 0.0]), a([2 * P, 0, 0.0]), a([0, -2 * P, 0.0])),
        (a([-L / 2, W / 2, H]), a([L, 0, 0.0]), a([0, -W, 0.0])),
        (a([-L / 2, -W / 2, H]), a([L, 0, 0.0]), a([0, 0, -H])),
        (a([L / 2, W / 2, H]), a([-L, 0, 0.0]), a([0, 0, -H])),
        (a([L / 2, -W / 2, H]), a([0, W, 0.0]), a([0, 0, -H])),
        (a([-L / 2, W / 2, H]), a([0, -W, 0.0]), a([0, 0, -H])),
    ]


def turntable_pose(k: int, n: int, dist: float = 220.0, elev_deg: float = 35.0) -> np.ndarray:
    """T_cam_obj of frame k of n: the object turns once about z in front of a fixed camera."""
    th = 2 * np.pi * k / n
    rz = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    e = np.deg2rad(elev_deg)
    target = np.array([0, 0, 15.0])
    c = target + [0, -dist * np.cos(e), dist * np.sin(e)]
    zc = (target - c) / np.linalg.norm(target - c)
    xc = np.cross(zc, [0, 0, 1.0])
    xc /= np.linalg.norm(xc)
    r = np.stack([xc, np.cross(zc, xc), zc])
    T = np.eye(4)
    T[:3, :3] = r @ rz
    T[:3, 3] = -r @ c
    return T


def render_turntable(out: Path, n: int = 20, width: int = 320, height: int = 240,
                     seed: int = 0, pose=turntable_pose) -> Path:
    """images/, masks/ and gt/ (camera.json, poses.json as `subscene synth` writes them);
    ``pose(k, n)`` gives T_cam_obj of frame k."""
    rng = np.random.default_rng(seed)
    for d in ("images", "masks", "gt"):
        (out / d).mkdir(parents=True, exist_ok=True)
    f = 0.9 * width
    K = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]])
    textures = [texture(rng) for _ in _faces()]
    frames = []
    for k in range(n):
        T = pose(k, n)
        R, t = T[:3, :3], T[:3, 3]
        cam_centre = -R.T @ t
        img = np.zeros((height, width, 3), np.uint8)
        mask = np.zeros((height, width), np.uint8)
        # a convex box on a plate: back-face culling is the whole visibility test
        for i, ((o, u, v), tex) in enumerate(zip(_faces(), textures, strict=True)):
            centre = o + (u + v) / 2
            normal = np.cross(u, v)
            away = np.array([0, 0, 1.0]) if i == 0 else centre - [0, 0, BOX[2] / 2]
            normal = normal if normal @ away > 0 else -normal
            if normal @ (cam_centre - centre) <= 0:
                continue
            s = tex.shape[0]
            H = K @ np.column_stack([R @ u / s, R @ v / s, R @ o + t])
            warped = cv2.warpPerspective(tex, H, (width, height))
            cover = cv2.warpPerspective(np.full((s, s), 255, np.uint8), H, (width, height),
                                        flags=cv2.INTER_NEAREST) > 0
            img[cover] = warped[cover]
            mask[cover] = 255
        name = f"{k + 1:06d}.jpg"
        cv2.imwrite(str(out / "images" / name), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
        cv2.imwrite(str(out / "masks" / f"{name}.png"), mask)
        frames.append({"frame": k + 1, "objects": {"1": T.tolist()}})
    cam = {"model": "PINHOLE", "width": width, "height": height, "fx": f, "fy": f,
           "cx": width / 2, "cy": height / 2}
    (out / "gt" / "camera.json").write_text(json.dumps(cam))
    (out / "gt" / "poses.json").write_text(json.dumps({"frames": frames}))
    return out


def surface_distance(p: np.ndarray) -> np.ndarray:
    """Distance (mm) from object-frame points to the box surface or the plate."""
    L, W, H = BOX
    q = np.abs(p - [0, 0, H / 2]) - [L / 2, W / 2, H / 2]
    d_box = np.abs(np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0))
    P = PLATE / 2
    dx = np.maximum(np.abs(p[:, 0]) - P, 0)
    dy = np.maximum(np.abs(p[:, 1]) - P, 0)
    return np.minimum(d_box, np.sqrt(dx**2 + dy**2 + p[:, 2] ** 2))


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity (s, R, t) minimising |s R src + t - dst|."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    U, S, Vt = np.linalg.svd(xd.T @ xs / len(src))
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / xs.var(0).sum())
    return s, R, mu_d - s * R @ mu_s


def gt_alignment(scene: Path, cameras_csv: Path) -> tuple[float, np.ndarray, np.ndarray, float]:
    """SfM -> object frame (mm) from camera centres; also the mean camera-centre residual."""
    poses = {f"{fr['frame']:06d}.jpg": np.array(fr["objects"]["1"])
             for fr in json.loads((scene / "gt" / "poses.json").read_text())["frames"]}
    with cameras_csv.open() as fh:
        rows = list(csv.DictReader(fh))
    sfm = np.array([[float(r["cx_world"]), float(r["cy_world"]), float(r["cz_world"])]
                    for r in rows])
    gt = np.array([-poses[r["image"]][:3, :3].T @ poses[r["image"]][:3, 3] for r in rows])
    s, R, t = umeyama(sfm, gt)
    residual = float(np.linalg.norm((s * (R @ sfm.T)).T + t - gt, axis=1).mean())
    return s, R, t, residual
