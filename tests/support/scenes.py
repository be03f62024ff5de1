"""Tiny videos drawn with OpenCV, with the true boxes of what moves in them."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pandas as pd


def make_scene(path: Path, n: int = 24, w: int = 320, h: int = 240, seed: int = 0,
               objects: tuple[str, ...] = ("slide", "spin")) -> pd.DataFrame:
    """A static textured wall with a sliding patch (id 1) and a patch spinning in place like a
    turntable object (id 2); returns the ground-truth boxes (frame,id,left,top,width,height)."""
    rng = np.random.default_rng(seed)
    bg = cv2.GaussianBlur(rng.integers(0, 255, (h, w, 3), dtype=np.uint8), (0, 0), 3)
    bg = cv2.normalize(bg, None, 40, 200, cv2.NORM_MINMAX)
    tex1 = cv2.resize(rng.integers(0, 255, (8, 12, 3), dtype=np.uint8), (60, 40),
                      interpolation=cv2.INTER_NEAREST)
    tex2 = cv2.resize(rng.integers(0, 255, (10, 10, 3), dtype=np.uint8), (50, 50),
                      interpolation=cv2.INTER_NEAREST)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, (w, h))
    gt = []
    for f in range(1, n + 1):
        img = bg.copy()
        if "slide" in objects:
            x, y = 20 + 6 * (f - 1), 30
            img[y:y + 40, x:x + 60] = tex1
            gt.append((f, 1, x, y, 60, 40))
        if "spin" in objects:
            cx, cy = 230, 160
            rot_m = cv2.getRotationMatrix2D((25, 25), 10 * (f - 1), 1.0)
            rot = cv2.warpAffine(tex2, rot_m, (50, 50))
            mask = cv2.warpAffine(np.full((50, 50), 255, np.uint8), rot_m, (50, 50)) > 0
            roi = img[cy - 25:cy + 25, cx - 25:cx + 25]
            roi[mask] = rot[mask]
            ys, xs = np.nonzero(mask)
            gt.append((f, 2, cx - 25 + xs.min(), cy - 25 + ys.min(), np.ptp(xs) + 1, np.ptp(ys) + 1))
        vw.write(img)
    vw.release()
    return pd.DataFrame(gt, columns=["frame", "id", "left", "top", "width", "height"])


def moving_square(n: int, size=(160, 120)) -> tuple[list[np.ndarray], list[tuple]]:
    """A textured 30 px square moving right over a textured background, and its true boxes."""
    rng = np.random.default_rng(0)
    bg = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    tex = rng.integers(0, 255, (30, 30, 3), dtype=np.uint8)
    frames, boxes = [], []
    for i in range(n):
        img = bg.copy()
        x, y = 10 + 3 * i, 40
        img[y:y + 30, x:x + 30] = tex
        frames.append(img)
        boxes.append((x, y, 30, 30))
    return frames, boxes
