"""Length, width and height of a cleaned object cloud (paper Tables 3 and 4).

The object stands on a turntable, so the meaningful box is upright: height along the up axis
(the turntable normal; the smallest-variance axis when unknown), length and width along the
dominant direction of the footprint's outline (a box's sides; an airplane's fuselage and
wings, where the minimum-area rectangle would lie diagonally), or for a round footprint
without sides along its longest extent, as a caliper reads it. Extents skip isolated stray
points at either end but keep thin parts (a tail fin, wing tips), which fixed percentiles cut.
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


#: Rotations of the footprint raster whose edge histograms are summed: a raster's own rows and
#: columns pull the gradient orientations towards 0 and 90 degrees (a box turned 9 degrees
#: against the cloud's axes read 0.5 degrees, 2.4 mm too wide); turned by several offsets and
#: turned back, that pull spreads over every angle while the outline's sides add up.
EDGE_ROTATIONS = 8
#: Peak of the edge histogram over its median below which the outline has no sides (a
#: broccoli: 1.6; a banana 5.9, an airplane 7.3-7.6, the truck and the car 16-27).
MIN_EDGE_CONTRAST = 3.0


def _edge_histogram(g: np.ndarray, cells: int = 200, bins: int = 360) -> np.ndarray:
    """Gradient-magnitude-weighted orientations (mod 90 degrees) of the rasterised footprint's
    outline, in ``bins`` bins over [0, 90)."""
    import cv2

    lo = g.min(0)
    cell = max(float((g.max(0) - lo).max()) / cells, 1e-12)
    ij = np.floor((g - lo) / cell).astype(np.int64) + 3
    occ = np.zeros(tuple(ij.max(0) + 4), np.float32)
    occ[ij[:, 0], ij[:, 1]] = 1.0
    occ = cv2.morphologyEx(occ, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    # holes inside a sparsely sampled footprint would add edges of every orientation: only
    # what the outside cannot reach counts (the raster's border is empty by its margin)
    outside = np.zeros((occ.shape[0] + 2, occ.shape[1] + 2), np.uint8)
    cv2.floodFill(occ.astype(np.uint8), outside, (0, 0), 1)
    occ = 1.0 - outside[1:-1, 1:-1].astype(np.float32)
    occ = cv2.GaussianBlur(occ, (5, 5), 1.0)
    d0 = cv2.Sobel(occ, cv2.CV_32F, 0, 1)  # along the first footprint axis (array rows)
    d1 = cv2.Sobel(occ, cv2.CV_32F, 1, 0)
    ang = np.mod(np.arctan2(d1, d0).ravel(), np.pi / 2)
    hist, _ = np.histogram(ang, bins=bins, range=(0, np.pi / 2), weights=np.hypot(d0, d1).ravel())
    return hist


def _edge_angle(g: np.ndarray, bins: int = 360) -> tuple[float, float]:
    """Dominant direction (mod 90 degrees) of the footprint's outline and its contrast (peak
    over median of the smoothed histogram): a box's sides, an airplane's wings and fuselage
    share one direction; a round footprint has none."""
    total = np.zeros(bins)
    for k in range(EDGE_ROTATIONS):
        phi = k * (np.pi / 2) / EDGE_ROTATIONS
        c, s = np.cos(phi), np.sin(phi)
        turned = g @ np.array([[c, s], [-s, c]])  # every edge turned by +phi
        total += np.roll(_edge_histogram(turned, bins=bins), -round(k * bins / EDGE_ROTATIONS))
    w = bins // 36  # +-1.25 degrees
    smooth = np.convolve(np.r_[total[-w:], total, total[:w]], np.ones(2 * w + 1) / (2 * w + 1),
                         "valid")
    angle = (int(np.argmax(smooth)) + 0.5) * (np.pi / 2) / bins
    return angle, float(smooth.max() / max(float(np.median(smooth)), 1e-12))


def _rect_area(g: np.ndarray, theta: float) -> float:
    a1 = np.array([np.cos(theta), np.sin(theta)])
    a2 = np.array([-a1[1], a1[0]])
    return float(np.ptp(g @ a1) * np.ptp(g @ a2))


def _footprint_axes(g: np.ndarray) -> tuple[np.ndarray, np.ndarray, str, float]:
    """Box axes of the footprint, how they were found, and the outline's edge contrast.

    With sides, the outline's dominant direction, refined to the smallest rectangle within
    +-6 degrees of it. The global minimum-area rectangle is not used: for a cross (an
    airplane) it lies diagonally and measures 79 x 77 mm of a 91 x 93 mm object. Without
    sides (a round footprint), a caliper's reading: the longest extent, and the extent across
    it; the smallest rectangle of a bumpy disc measured the demo broccoli 84.8 of its 90 mm."""
    sample = g if len(g) <= 20000 else g[np.random.default_rng(0).choice(len(g), 20000, replace=False)]
    theta0, contrast = _edge_angle(g)
    if contrast >= MIN_EDGE_CONTRAST:
        cands = theta0 + np.radians(np.arange(-6.0, 6.001, 0.1))
        theta = float(min(cands, key=lambda t: _rect_area(sample, t)))
        how = "outline"
    else:
        cands = np.radians(np.arange(0.0, 180.0, 0.25))
        theta = float(max(cands, key=lambda t: np.ptp(sample @ [np.cos(t), np.sin(t)])))
        how = "caliper"
    a1 = np.array([np.cos(theta), np.sin(theta)])
    return a1, np.array([-a1[1], a1[0]]), how, contrast


def robust_extent(values: np.ndarray, neighbours: int = 5, gap_fraction: float = 0.01) -> float:
    """max - min of the body of ``values``: from each end, skip points that have fewer than
    ``neighbours`` others within ``gap_fraction`` of the central range (isolated strays);
    thin parts (a fin, a wing tip) are contiguous and stay."""
    v = np.sort(np.asarray(values, dtype=np.float64))
    if len(v) <= 2 * neighbours:
        return float(v[-1] - v[0]) if len(v) else 0.0
    p5, p95 = np.percentile(v, [5, 95])
    gap = gap_fraction * max(p95 - p5, 1e-12)
    dense = (v[neighbours:] - v[:-neighbours]) <= gap  # v[i] .. v[i + m] within the gap
    lo_i = int(np.argmax(dense))
    hi_i = len(dense) - 1 - int(np.argmax(dense[::-1])) + neighbours
    return float(v[hi_i] - v[lo_i])


def _local_planes(xyz: np.ndarray, tree, k: int, chunk: int, workers: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Centroid and normal of each point's ``k`` nearest neighbours."""
    from subscene.evaluation.c2c import smallest_eigenpairs

    centres = np.empty_like(xyz)
    normals = np.empty_like(xyz)
    for s in range(0, len(xyz), chunk):
        _, j = tree.query(xyz[s:s + chunk], k=k, workers=workers)
        nb = xyz[j]
        centres[s:s + chunk] = nb.mean(1)
        dev = nb - centres[s:s + chunk, None]
        _, normals[s:s + chunk] = smallest_eigenpairs(np.einsum("mki,mkj->mij", dev, dev))
    return centres, normals


def project_to_surface(xyz: np.ndarray, k: int = 30, chunk: int = 50_000,
                       workers: int = -1, voxel: float = 0.0) -> np.ndarray:
    """Each point moved onto a least-squares plane of its neighbourhood: the surface the points
    sample, without the noise across it (a moving-least-squares step of degree one). Measured
    at their extremes, raw points overstate every dimension by about the noise amplitude on
    each side.

    With ``voxel`` > 0 the planes are fitted to ``k`` neighbours among the voxel means of the
    cloud, so that each plane spans ``voxel`` x sqrt(k) rather than the point spacing (stereo
    error is correlated over a whole matching window); each point is still moved along the
    normal only, so the edges of what was seen stay where they were (averaging the points
    themselves would pull an open edge in by half a voxel)."""
    from scipy.spatial import cKDTree

    xyz = np.asarray(xyz, dtype=np.float64)
    support = voxel_mean(xyz, voxel) if voxel > 0 else xyz
    k = min(k, len(support))
    tree = cKDTree(support)
    centres, normals = _local_planes(support, tree, k, chunk, workers)
    if support is not xyz:
        _, idx = tree.query(xyz, k=1, workers=workers)
        centres, normals = centres[idx], normals[idx]
    off = ((xyz - centres) * normals).sum(1)
    return xyz - off[:, None] * normals


def voxel_mean(xyz: np.ndarray, voxel: float) -> np.ndarray:
    """One point per occupied voxel of edge ``voxel``: the mean of the points inside."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(xyz, np.float64)))
    return np.asarray(pcd.voxel_down_sample(voxel).points)


def dimensions(xyz: np.ndarray, up: np.ndarray | None = None) -> dict:
    """Upright box: {length, width, height, up, axes} with length >= width."""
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
    height = robust_extent((xyz - c) @ u)
    g = np.column_stack([(xyz - c) @ e1, (xyz - c) @ e2])
    # orientation from the footprint without its most remote stray points
    r = np.linalg.norm(g - np.median(g, 0), axis=1)
    core = g[r <= np.percentile(r, 99.5)]
    a1, a2, how, contrast = _footprint_axes(core)
    ext = [robust_extent(g @ a) for a in (a1, a2)]
    order = np.argsort(ext)[::-1]
    axes2 = [a1, a2]
    length_axis = axes2[order[0]][0] * e1 + axes2[order[0]][1] * e2
    width_axis = axes2[order[1]][0] * e1 + axes2[order[1]][1] * e2
    return {
        "length": ext[order[0]], "width": ext[order[1]], "height": height,
        "method": f"upright box, footprint axes by {how}", "edge_contrast": contrast,
        "up": u.tolist(),
        "up_from": up_from, "length_axis": length_axis.tolist(),
        "width_axis": width_axis.tolist(),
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
