"""Length, width and height of a cleaned object cloud (paper Tables 3 and 4).

The object stands on a turntable, so the meaningful box is upright: height along the up axis
(the turntable normal; the smallest-variance axis when unknown), length and width from the
minimum-area rectangle of the footprint (rotating calipers, ``cv2.minAreaRect``). Extents are
taken between robust percentiles so that a few stray points do not inflate them.
"""

from __future__ import annotations

import numpy as np

from subscene.core.errors import InputError


def _basis(up: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u = up / np.linalg.norm(up)
    a = np.array([1.0, 0, 0]) if abs(u[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(u, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1), u


def dimensions(
    xyz: np.ndarray, up: np.ndarray | None = None, lo: float = 0.5, hi: float = 99.5
) -> dict:
    """Upright box: {length, width, height, up, axes} with length >= width."""
    import cv2

    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    if len(xyz) < 4:
        raise InputError(f"need at least 4 points to measure dimensions, got {len(xyz)}")
    c = xyz.mean(0)
    if up is None:
        _, _, vt = np.linalg.svd(xyz - c, full_matrices=False)
        up = vt[2]
        up_from = "smallest-variance axis"
    else:
        up_from = "given"
    e1, e2, u = _basis(np.asarray(up, dtype=np.float64))
    h = (xyz - c) @ u
    height = float(np.percentile(h, hi) - np.percentile(h, lo))
    g = np.column_stack([(xyz - c) @ e1, (xyz - c) @ e2])
    # orientation from the footprint without its most remote stray points
    r = np.linalg.norm(g - np.median(g, 0), axis=1)
    core = g[r <= np.percentile(r, hi)]
    (_, _), (_, _), _ = rect = cv2.minAreaRect(core.astype(np.float32))
    corners = cv2.boxPoints(rect).astype(np.float64)
    a1 = corners[1] - corners[0]
    a1 /= np.linalg.norm(a1)
    a2 = np.array([-a1[1], a1[0]])
    ext = []
    for a in (a1, a2):
        p = g @ a
        ext.append(float(np.percentile(p, hi) - np.percentile(p, lo)))
    order = np.argsort(ext)[::-1]
    axes2 = [a1, a2]
    length_axis = axes2[order[0]][0] * e1 + axes2[order[0]][1] * e2
    width_axis = axes2[order[1]][0] * e1 + axes2[order[1]][1] * e2
    return {
        "length": ext[order[0]], "width": ext[order[1]], "height": height,
        "method": "upright min-area rectangle", "up": u.tolist(), "up_from": up_from,
        "length_axis": length_axis.tolist(), "width_axis": width_axis.tolist(),
        "percentiles": [lo, hi],
    }


def oriented_box_dimensions(xyz: np.ndarray) -> dict:
    """Minimal oriented bounding box (no notion of up): extents sorted as length >= width >= height."""
    import open3d as o3d

    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    if len(xyz) < 4:
        raise InputError(f"need at least 4 points to measure dimensions, got {len(xyz)}")
    p = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    box = p.get_minimal_oriented_bounding_box()
    ext = sorted((float(e) for e in box.extent), reverse=True)
    return {"length": ext[0], "width": ext[1], "height": ext[2], "method": "minimal oriented box"}
