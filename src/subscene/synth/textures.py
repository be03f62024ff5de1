"""Seeded procedural textures.

Objects get a solid (3D) colour texture sampled at the object-frame position in the fragment
shader: no UVs needed, no seams, and the same volume gives the PLY vertex colours. Its content is
built for SIFT: coloured blobs at two scales (difference-of-Gaussian blobs are exactly what SIFT
detects) over a slowly varying hue, never periodic. Scenery (table, wall, turntable) gets 2D
images drawn with OpenCV: clutter of rectangles, discs, strokes and letters.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from subscene.synth.objects import Mesh

VOXEL_MM = 0.5
MAX_VOXELS = 2_500_000


@dataclass
class VolumeTexture:
    rgb: np.ndarray  # (nz, ny, nx, 3) uint8
    origin: np.ndarray  # (3,) mm, object-frame position of the volume's corner
    extent: np.ndarray  # (3,) mm

    def sample(self, pts: np.ndarray) -> np.ndarray:
        """Trilinear colours (N, 3) uint8 at object-frame points, as the GPU samples them."""
        shape = np.asarray(self.rgb.shape[:3][::-1], float)  # nx, ny, nz
        # GL texel centres sit at (i + 0.5) / n.
        idx = (pts - self.origin) / self.extent * shape - 0.5
        coords = idx[:, ::-1].T  # z, y, x order for ndimage
        out = np.stack([ndimage.map_coordinates(self.rgb[..., c].astype(np.float32), coords,
                                                order=1, mode="nearest") for c in range(3)], 1)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _bandpass(rng: np.random.Generator, shape: tuple[int, ...], sigma: float) -> np.ndarray:
    white = rng.standard_normal(shape).astype(np.float32)
    out = (ndimage.gaussian_filter(white, sigma, truncate=3.0)
           - ndimage.gaussian_filter(white, 2 * sigma, truncate=3.0))
    return out / (out.std() + 1e-6)


def _interp_matrix(n_fine: int, n_coarse: int) -> np.ndarray:
    """Linear interpolation weights (n_fine, n_coarse) mapping a coarse axis onto a fine one."""
    pos = (np.arange(n_fine) + 0.5) / n_fine * (n_coarse - 1)
    i0 = np.clip(np.floor(pos).astype(int), 0, n_coarse - 2)
    f = (pos - i0).astype(np.float32)
    m = np.zeros((n_fine, n_coarse), np.float32)
    m[np.arange(n_fine), i0] = 1 - f
    m[np.arange(n_fine), i0 + 1] = f
    return m


def _smooth_colours(rng: np.random.Generator, shape: tuple[int, int, int], cell: float,
                    vivid: float) -> np.ndarray:
    coarse = tuple(max(2, int(np.ceil(s / cell)) + 1) for s in shape)
    c = rng.random((*coarse, 3)).astype(np.float32)
    c = vivid * c + (1 - vivid) * c.mean(axis=-1, keepdims=True)
    # Separable linear upsampling: much faster than ndimage.zoom on a 4D array.
    mz, my, mx = (_interp_matrix(s, k) for s, k in zip(shape, coarse, strict=True))
    c = np.einsum("za,abdc->zbdc", mz, c, optimize=True)
    c = np.einsum("yb,zbdc->zydc", my, c, optimize=True)
    return np.einsum("xd,zydc->zyxc", mx, c, optimize=True)


def object_volume(mesh: Mesh, seed: int, salt: int = 0, voxel_mm: float = VOXEL_MM,
                  tint: tuple[float, float, float] = (0.6, 0.6, 0.6)) -> VolumeTexture:
    """Solid texture over the mesh's bounding box; ``voxel_mm`` about one image pixel's footprint
    (coarser for small renders, which keeps tiny test scenes fast)."""
    lo, hi = mesh.bounds
    lo, hi = lo - 1.0, hi + 1.0
    extent = hi - lo
    voxel = max(voxel_mm, VOXEL_MM, float(np.cbrt(np.prod(extent) / MAX_VOXELS)))
    nx, ny, nz = (int(np.ceil(e / voxel)) for e in extent)
    shape = (nz, ny, nx)
    rng = np.random.default_rng([seed, 7919, salt])
    base = _smooth_colours(rng, shape, cell=12.0 / voxel, vivid=0.9)
    accent = _smooth_colours(rng, shape, cell=7.0 / voxel, vivid=1.0)
    big = _bandpass(rng, shape, 2.2 / voxel)  # ~2 mm blobs
    small = _bandpass(rng, shape, 0.9 / voxel)  # ~1 mm blobs
    # A dominant tint keeps objects apart for appearance-based trackers; blobs carry the detail.
    col = 0.55 * np.asarray(tint, np.float32) + 0.1 + 0.35 * base
    col = np.where((big > 0.9)[..., None], 0.15 + 0.85 * accent, col)
    col = np.where((big < -1.1)[..., None], 1.0 - 0.8 * base, col)
    col = np.where((small > 1.1)[..., None], 0.06, col)
    col = np.where((small < -1.3)[..., None], 0.95, col)
    rgb = np.clip(col * 255.0, 0, 255).astype(np.uint8)
    return VolumeTexture(rgb=np.ascontiguousarray(rgb), origin=lo, extent=np.array([nx, ny, nz]) * voxel)


def vertex_colours(mesh: Mesh, volume: VolumeTexture) -> np.ndarray:
    return volume.sample(mesh.vertices)


_LETTERS = "ABCDEFGHJKLMNPQRSTUVWXYZ0123456789#&%@"


def clutter_image(seed: int, salt: int, size: tuple[int, int], n_shapes: int,
                  dark: bool = False) -> np.ndarray:
    """A busy, non-repeating RGB image (h, w, 3) uint8 of overlapping shapes and letters."""
    w, h = size
    rng = np.random.default_rng([seed, 104729, salt])
    lo, hi = (10, 70) if dark else (40, 255)
    img = np.empty((h, w, 3), np.uint8)
    img[:] = rng.integers(lo, hi, size=3)
    # All random draws up front (vectorised); the loop only calls OpenCV.
    n = n_shapes
    colours = rng.integers(lo, hi, size=(n, 3)).tolist()
    kinds = rng.random(n)
    xs, ys = rng.integers(0, w, n).tolist(), rng.integers(0, h, n).tolist()
    # Log-uniform sizes: many small shapes (features at every scale), a few big ones.
    sizes = (min(w, h) * np.exp(rng.uniform(np.log(0.003), np.log(0.04), n))).astype(int)
    d1, d2 = rng.random((2, n))
    filled = (rng.random(n) < 0.7).tolist()
    thick = rng.integers(1, 4, n).tolist()
    letters = rng.choice(list(_LETTERS), size=(n, 5))
    n_letters = rng.integers(1, 6, n).tolist()
    for k in range(n):
        x, y, s, c = xs[k], ys[k], int(sizes[k]), colours[k]
        if kinds[k] < 0.3:
            x2, y2 = x + 2 + int(d1[k] * 3 * s), y + 2 + int(d2[k] * 3 * s)
            cv2.rectangle(img, (x, y), (x2, y2), c, -1 if filled[k] else 2)
        elif kinds[k] < 0.6:
            cv2.circle(img, (x, y), max(1, s), c, -1 if filled[k] else 2)
        elif kinds[k] < 0.8:
            x2, y2 = x + int((d1[k] * 8 - 4) * s), y + int((d2[k] * 8 - 4) * s)
            cv2.line(img, (x, y), (x2, y2), c, thick[k], lineType=cv2.LINE_AA)
        else:
            text = "".join(letters[k, : n_letters[k]])
            cv2.putText(img, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, max(0.3, s / 25), c,
                        1 + thick[k] // 2, lineType=cv2.LINE_AA)
    return img
