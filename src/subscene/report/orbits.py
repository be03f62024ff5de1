"""Camera orbits: how close each cloud's camera centres come to a turntable's circle.

A still camera looking at a turntable becomes, in the object's frame, a camera on a circle at
constant height; the fit below measures how far an engine's cameras are from that (the
``camera_orbits`` table, and the plane and height panels of Figure 11).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd


def camera_positions(rec: dict[str, Any]) -> tuple[np.ndarray, str] | None:
    """Camera centres of a record in mm (× scale factor), or SfM units if it was not scaled."""
    cams = rec.get("cameras") or {}
    centres = np.asarray(cams.get("centres") or [], float).reshape(-1, 3)
    if len(centres) == 0:
        return None
    factor = (rec.get("metrics") or {}).get("scale_factor")
    if factor is None or not math.isfinite(float(factor)):
        return centres, "SfM units"
    return centres * float(factor), "mm"


def orbit_fit(points: np.ndarray) -> dict[str, Any]:
    """Best plane + circle through camera centres.

    Returns the in-plane/height coordinates (u, v, h) with the plane normal oriented so the
    cameras, taken in image order, turn counter-clockwise about it; the circle radius and
    its SD; the in-plane axis ratio (minor/major spread, 1 for a full uniform circle) and
    the height SD.
    """
    centre = points.mean(axis=0)
    q = points - centre
    _, sing, vt = np.linalg.svd(q, full_matrices=False)
    u_ax, v_ax, n_ax = vt[0], vt[1], np.cross(vt[0], vt[1])
    u, v = q @ u_ax, q @ v_ax
    turn = np.sum(np.diff(np.unwrap(np.arctan2(v, u))))
    if turn < 0:  # flip so the normal follows the right-hand rule of the camera sequence
        v_ax, n_ax = -v_ax, -n_ax
        v = -v
    h = q @ n_ax
    design = np.column_stack([2 * u, 2 * v, np.ones_like(u)])
    (a, b, c), *_ = np.linalg.lstsq(design, u * u + v * v, rcond=None)
    radius = math.sqrt(max(c + a * a + b * b, 0.0))
    radii = np.hypot(u - a, v - b)
    return {
        "uvh": np.column_stack([u, v, h]),
        "normal": n_ax,
        "radius": radius,
        "radius_sd": float(radii.std()),
        "axis_ratio": float(sing[1] / sing[0]) if sing[0] > 0 else float("nan"),
        "height_sd": float(h.std()),
    }


def camera_orbits(recs: Sequence[dict[str, Any]]) -> pd.DataFrame:
    """Beyond the paper: each cloud's camera centres fitted to a circle (mm when scaled)."""
    cols = ["video", "subject", "variant", "engine", "n_cameras", "radius", "radius_sd",
            "axis_ratio", "height_sd", "units"]
    rows = []
    for rec in recs:
        got = camera_positions(rec)
        if got is None:
            continue
        pts, units = got
        row = {"video": rec.get("video"), "subject": rec.get("subject"),
               "variant": rec.get("variant"), "engine": rec.get("engine"),
               "n_cameras": len(pts), "units": units}
        if len(pts) >= 3:
            fit = orbit_fit(pts)
            row.update({k: fit[k] for k in ("radius", "radius_sd", "axis_ratio", "height_sd")})
        rows.append(row)
    return pd.DataFrame(rows, columns=cols)
