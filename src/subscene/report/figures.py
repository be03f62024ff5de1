"""Figures for the report: camera positions (paper Figure 11), masked vs raw, scale errors.

Called by :func:`subscene.report.tables.build_tables`; every function writes a PNG even when all
inputs are NA (a figure saying so), so workflow outputs always exist.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from subscene.core.atomic import atomic_path  # noqa: E402
from subscene.core.groundtruth import SUBJECT_ORDER  # noqa: E402
from subscene.report.orbits import camera_positions, orbit_fit  # noqa: E402

logger = logging.getLogger(__name__)

_VARIANT_LABELS = {
    "masked": "masked",
    "masked_colmap": "masked (COLMAP mask)",
    "raw": "raw",
    "controlled": "controlled",
    "reference": "reference",
}


# --------------------------------------------------------------------------- figures


def _save(fig: plt.Figure, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    plt.close(fig)
    return path


def _empty(path: Path, title: str, message: str) -> Path:
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.axis("off")
    ax.set_title(title)
    ax.text(0.5, 0.5, message, ha="center", va="center", wrap=True)
    return _save(fig, path)


def figure_cameras(recs: Sequence[dict[str, Any]], engines: Sequence[str], path: Path,
                   subject: str = "truck",
                   variants: Sequence[str] = ("controlled", "reference")) -> Path:
    """Paper Figure 11: 3D camera positions and heights per engine for one subject."""
    chosen: dict[str, dict[str, Any]] = {}
    for variant in variants:
        for rec in recs:
            if (rec.get("subject") == subject and rec.get("variant") == variant
                    and rec.get("scene_kind") != "multi" and camera_positions(rec) is not None):
                chosen.setdefault(rec.get("engine"), rec)
    title = f"Camera positions — {subject} ({'/'.join(variants)})"
    if not chosen:
        return _empty(path, title, f"NA: no registered cameras for {subject}")
    n = len(engines)
    fig = plt.figure(figsize=(4.6 * n, 12))
    for col, engine in enumerate(engines):
        rec = chosen.get(engine)
        ax3 = fig.add_subplot(3, n, col + 1, projection="3d")
        axp = fig.add_subplot(3, n, n + col + 1)
        axh = fig.add_subplot(3, n, 2 * n + col + 1)
        label = chr(ord("a") + col)
        if rec is None:
            ax3.set_title(f"({label}) {engine}: NA")
            for ax in (axp, axh):
                ax.text(0.5, 0.5, "NA", ha="center", va="center", transform=ax.transAxes)
            continue
        pts, units = camera_positions(rec)  # type: ignore[misc]
        idx = np.arange(len(pts))
        ax3.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c=idx, cmap="viridis", s=10)
        # equal axes so a tilted circle is drawn as an ellipse of the right shape, not a line
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        mid, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-9)
        ax3.set_xlim(mid[0] - half, mid[0] + half)
        ax3.set_ylim(mid[1] - half, mid[1] + half)
        ax3.set_zlim(mid[2] - half, mid[2] + half)
        ax3.set_box_aspect((1, 1, 1))
        ax3.set_title(f"({label}) {engine} camera 3D positions [{units}]")
        ax3.set_xlabel("x")
        ax3.set_ylabel("y")
        ax3.set_zlabel("z")
        if len(pts) >= 3:
            fit = orbit_fit(pts)
            uvh = fit["uvh"]
            # seen along the fitted turntable axis a circle stays a circle: equal axes
            axp.scatter(uvh[:, 0], uvh[:, 1], c=idx, cmap="viridis", s=10)
            axp.set_aspect("equal", adjustable="datalim")
            axp.set_xlabel(f"in-plane u [{units}]")
            axp.set_ylabel(f"in-plane v [{units}]")
            axp.set_title(f"r = {fit['radius']:.1f} ± {fit['radius_sd']:.1f}, "
                          f"axis ratio {fit['axis_ratio']:.2f}")
            axp.grid(alpha=0.3)
            axh.plot(idx, uvh[:, 2], ".-", lw=0.8)
            # at least ±1 % of the radius, so round-off on a flat orbit does not look like a wobble
            half = max(np.ptp(uvh[:, 2]) / 2, 0.01 * fit["radius"], 1e-9) * 1.1
            mid = (uvh[:, 2].max() + uvh[:, 2].min()) / 2
            axh.set_ylim(mid - half, mid + half)
            axh.set_ylabel(f"height along turntable axis [{units}]")
            axh.set_title(f"height SD {fit['height_sd']:.2f} {units}")
        axh.set_xlabel("camera (image order)")
        axh.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def _ordered(values: Sequence[Any], preferred: Sequence[str]) -> list[str]:
    uniq = {str(v) for v in values if isinstance(v, str)}
    return [p for p in preferred if p in uniq] + sorted(uniq - set(preferred))


def _grouped_bars(df: pd.DataFrame, value: str, err: str | None, engines: Sequence[str],
                  variants: Sequence[str], ylabel: str, title: str, path: Path,
                  log_if_spread: bool = False) -> Path:
    """``log_if_spread``: a log axis where the values span more than two decades (a smeared
    raw cloud 200 mm off would flatten 0.1 mm masked bars to nothing)."""
    subjects = _ordered(list(df["subject"]), SUBJECT_ORDER)
    if df.empty or not subjects or df[value].notna().sum() == 0:
        return _empty(path, title, "NA: no values to plot")
    positive = df[value][df[value] > 0]
    log = bool(log_if_spread and len(positive) and positive.max() > 100 * positive.min())
    fig, axes = plt.subplots(1, len(engines), figsize=(1.2 + 1.6 * len(subjects) * len(engines), 4),
                             sharey=True, squeeze=False)
    width = 0.8 / max(len(variants), 1)
    x = np.arange(len(subjects))
    for ax, engine in zip(axes[0], engines, strict=True):
        for j, variant in enumerate(variants):
            vals, errs = [], []
            for subject in subjects:
                sel = df[(df["engine"] == engine) & (df["variant"] == variant)
                         & (df["subject"] == subject)]
                v = sel[value].dropna()
                vals.append(float(v.iloc[0]) if len(v) else np.nan)
                e = sel[err].dropna() if err else pd.Series(dtype=float)
                errs.append(float(e.iloc[0]) if len(e) else 0.0)
            pos = x - 0.4 + width * (j + 0.5)
            heights, spread = np.nan_to_num(vals), np.asarray(errs)
            # the values are distances and errors: an SD bar stops at 0 (mean - SD < 0 drew
            # the broccoli's 0.1 +- 0.33 mm down to -0.23 mm), and on a log axis short of it
            yerr = ([np.minimum(spread, (0.9 if log else 1.0) * heights), spread]
                    if err else None)
            ax.bar(pos, heights, width, yerr=yerr, capsize=2,
                   label=_VARIANT_LABELS.get(variant, variant))
            for p, v in zip(pos, vals, strict=True):
                if np.isnan(v):
                    ax.text(p, 0.01, "NA", ha="center", va="bottom", fontsize=7, rotation=90,
                            transform=ax.get_xaxis_transform())
        if log:
            ax.set_yscale("log")
        ax.set_xticks(x, [s.capitalize() for s in subjects])
        ax.set_title(engine)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel(ylabel)
    axes[0][-1].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def write_figures(recs: Sequence[dict[str, Any]], df: pd.DataFrame, table3: pd.DataFrame,
                  figures_dir: Path, engines: Sequence[str], subject: str = "truck",
                  variants: Sequence[str] = ("controlled", "reference")) -> list[Path]:
    """All report figures; returns the PNG paths."""
    figures_dir = Path(figures_dir)
    out = [figure_cameras(recs, engines, figures_dir / "figure11_cameras.png", subject, variants)]
    # one bar per subject × variant: the paper's turntable videos only (orbit scenes would
    # share the cells)
    single = df[df["scene_kind"].isin(["uncontrolled", "controlled"])]
    mr_variants = [v for v in ("masked", "masked_colmap", "raw") if v in set(single["variant"])]
    out.append(_grouped_bars(single[single["variant"].isin(mr_variants)], "mean", "sd", engines,
                             mr_variants, "mean C2C distance to reference [mm] (± SD, ≥ 0)",
                             "Masked vs raw: distance to the reference cloud",
                             figures_dir / "masked_vs_raw.png", log_if_spread=True))
    scale_variants = _ordered(list(df["variant"]), list(_VARIANT_LABELS))
    out.append(_grouped_bars(single, "scale_error_pct", None, engines, scale_variants,
                             "held-out pair error [%]", "Scale check on the held-out pair",
                             figures_dir / "scale_errors.png"))
    t3 = table3.drop(columns=["variant"], errors="ignore").rename(columns={"dimension": "variant"})
    out.append(_grouped_bars(t3, "error_mm", None, engines, ["length", "width", "height"],
                             "|measured − true| [mm]", "Dimension errors (Table 3)",
                             figures_dir / "dimension_errors.png"))
    logger.info("wrote %d figures to %s", len(out), figures_dir)
    return out
