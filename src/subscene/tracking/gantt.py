"""Track profiles (paper Figure 10 and Table 9): lifetimes of the IDs before and after merging.

- ``gantt``: two panels (before / after the correction), one row per ID, a bar over each run
  of consecutive frames where the ID has a box (so holes show), coloured by the true object
  the ID mostly overlaps when ground truth is given, else by ID.
- ID table: per true object, the IDs that track it before and after merging (paper Table 9:
  Object | Correct IDs | Merged IDs; IDs matching no object are "Other"), plus coverage: the
  fraction of the object's visible gt frames covered (IoU >= ``iou``) by one single merged
  ID, the best of the IDs assigned to that object.

A track ID belongs to the gt object that it overlaps with IoU >= ``iou`` (best gt box of
each frame) in more than ``min_fraction`` of its own frames: :mod:`subscene.core.matching`,
the rule ``objects`` uses too.
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from subscene.core import groundtruth, matching
from subscene.core.atomic import atomic_path
from subscene.core.errors import ConfigError
from subscene.core.groundtruth import read_gt_boxes, read_objects_json
from subscene.core.mot import check_one_box_per_id_and_frame, read_mot, track_classes
from subscene.core.options import add_options, from_args, opt, validate

logger = logging.getLogger(__name__)

OTHER = "Other"
TABLE_COLUMNS = ["object", "gt_id", "ids_before", "ids_after", "n_ids_before", "n_ids_after",
                 "frames_visible", "best_id_before", "best_id_coverage_before", "best_id",
                 "best_id_coverage"]


@dataclass(frozen=True)
class GanttOptions:
    """How track IDs are matched to true objects, and the chart's resolution."""

    iou: float = opt(matching.MATCH_IOU, gt=0.0, max=1.0)
    """IoU with a gt box for a track box to count as that object"""
    min_fraction: float = opt(matching.MATCH_FRACTION, min=0.0, flag="--min-fraction")
    """an ID belongs to an object when it matches it in more than this fraction of its frames
    (in [0, 1))"""
    dpi: int = opt(120, min=20, max=1200)
    """PNG resolution"""

    def __post_init__(self) -> None:
        validate(self, "gantt")
        if not self.min_fraction < 1.0:
            raise ConfigError(f"gantt min_fraction (--min-fraction): {self.min_fraction!r} must "
                              f"be below 1 (no ID matches in more than all of its frames)")


@dataclass(frozen=True)
class GanttResult:
    gantt: Path
    table: Path | None
    markdown: Path | None


def frame_runs(frames) -> list[tuple[int, int]]:
    """Runs of consecutive frames as ``(first, length)``: ``[1,2,3,7] -> [(1,3),(7,1)]``."""
    f = np.unique(np.asarray(frames, dtype=np.int64))
    if f.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(f) != 1)
    starts = np.r_[f[0], f[breaks + 1]]
    ends = np.r_[f[breaks], f[-1]]
    return [(int(s), int(e - s + 1)) for s, e in zip(starts, ends, strict=True)]


def assign_ids(tracks: pd.DataFrame, gt: pd.DataFrame, options: GanttOptions | None = None
               ) -> dict[int, int | None]:
    """Track ID -> the gt object ID it mostly overlaps, or None ("Other")."""
    options = options or GanttOptions()
    return matching.assign_ids(tracks, gt, options.iou, options.min_fraction)


def _best_cover(tracks: pd.DataFrame, gt: pd.DataFrame, assignment: dict[int, int | None],
                iou: float) -> dict[int, tuple[int, int]]:
    """gt object -> (best of its own track IDs, number of its visible frames that ID covers).

    Only IDs assigned to the object count: an ID that mostly follows another object (e.g. a
    box spanning both while they pass) is not this object's track.
    """
    m = matching.frame_matches(tracks, gt, iou)
    m = m.loc[[assignment.get(int(i)) == int(g) for i, g in zip(m["id"], m["gt_id"],
                                                                   strict=True)]]
    if m.empty:
        return {}
    cov = m.drop_duplicates(["gt_id", "id", "frame"]).groupby(["gt_id", "id"]).size()
    cov = cov.rename("n").reset_index().sort_values(["gt_id", "n", "id"],
                                                   ascending=[True, False, True])
    return {int(r.gt_id): (int(r.id), int(r.n))
            for r in cov.drop_duplicates("gt_id").itertuples(index=False)}


def object_names(gt_path: Path | None, names_path: Path | None = None) -> dict[int, str]:
    """gt ID -> name from ``names_path`` or else the ``objects.json`` beside the gt."""
    if names_path is not None:
        return {i: o.name for i, o in read_objects_json(names_path).items()}
    return groundtruth.object_names(gt_path)


def _ids_text(ids: list[int]) -> str:
    return ", ".join(str(i) for i in sorted(ids))


def id_table(before: pd.DataFrame, after: pd.DataFrame, gt: pd.DataFrame,
             names: dict[int, str] | None = None, options: GanttOptions | None = None
             ) -> pd.DataFrame:
    """Paper Table 9 as a tidy frame: one row per true object, then one "Other" row."""
    options = options or GanttOptions()
    names = names or {}
    a_before, a_after = assign_ids(before, gt, options), assign_ids(after, gt, options)
    cover_before = _best_cover(before, gt, a_before, options.iou)
    cover_after = _best_cover(after, gt, a_after, options.iou)
    visible = gt.groupby("id")["frame"].nunique()
    rows = []
    for gid in sorted(int(g) for g in visible.index):
        ib = [i for i, g in a_before.items() if g == gid]
        ia = [i for i, g in a_after.items() if g == gid]
        bb, nb = cover_before.get(gid, (None, 0))
        ba, na = cover_after.get(gid, (None, 0))
        rows.append({
            "object": names.get(gid, f"object {gid}"), "gt_id": gid,
            "ids_before": _ids_text(ib), "ids_after": _ids_text(ia),
            "n_ids_before": len(ib), "n_ids_after": len(ia),
            "frames_visible": int(visible[gid]),
            "best_id_before": bb, "best_id_coverage_before": nb / visible[gid],
            "best_id": ba, "best_id_coverage": na / visible[gid],
        })
    ob = [i for i, g in a_before.items() if g is None]
    oa = [i for i, g in a_after.items() if g is None]
    rows.append({"object": OTHER, "gt_id": None, "ids_before": _ids_text(ob),
                 "ids_after": _ids_text(oa), "n_ids_before": len(ob), "n_ids_after": len(oa),
                 "frames_visible": None, "best_id_before": None,
                 "best_id_coverage_before": None, "best_id": None, "best_id_coverage": None})
    df = pd.DataFrame(rows, columns=TABLE_COLUMNS)
    for c in ("gt_id", "frames_visible", "best_id_before", "best_id"):
        df[c] = df[c].astype("Int64")
    return df


def merged_id_table(before: pd.DataFrame, after: pd.DataFrame,
                    options: GanttOptions | None = None) -> pd.DataFrame:
    """Table 9 without ground truth: each merged ID is an object; which IDs did it gather?"""
    pseudo_gt = after[["frame", "id", "left", "top", "width", "height"]]
    tab = id_table(before, after, pseudo_gt, {int(i): f"id{int(i)}" for i in after["id"].unique()},
                   options)
    n = len(tab)
    # a merged ID covers itself completely: coverage says nothing without ground truth
    return tab.assign(best_id_before=pd.array([pd.NA] * n, dtype="Int64"),
                      best_id_coverage_before=pd.array([pd.NA] * n, dtype="Float64"),
                      best_id=pd.array([pd.NA] * n, dtype="Int64"),
                      best_id_coverage=pd.array([pd.NA] * n, dtype="Float64"))


def table_markdown(table: pd.DataFrame) -> str:
    """The paper's Table 9 layout, then the coverage of each object by its best merged ID."""
    lines = ["| Object | Correct IDs | Merged IDs |", "|---|---|---|"]
    for r in table.itertuples(index=False):
        lines.append(f"| {r.object} | {r.ids_before or '–'} | {r.ids_after or '–'} |")
    if table["best_id_coverage"].isna().all():
        return "\n".join(lines) + "\n"
    lines += ["", "| Object | Visible frames | Best ID before | Coverage before "
              "| Best merged ID | Coverage after |", "|---|---|---|---|---|---|"]
    for r in table.loc[table["object"] != OTHER].itertuples(index=False):
        def pct(v: float) -> str:
            return "–" if pd.isna(v) else f"{100 * v:.1f} %"

        def num(v: object) -> str:
            return "–" if pd.isna(v) else str(v)

        lines.append(f"| {r.object} | {r.frames_visible} | {num(r.best_id_before)} | "
                     f"{pct(r.best_id_coverage_before)} | {num(r.best_id)} | "
                     f"{pct(r.best_id_coverage)} |")
    return "\n".join(lines) + "\n"


def _panel(ax, tracks: pd.DataFrame, colours: dict[int, tuple], title: str,
           xlim: tuple[float, float], classes: dict[int, str] | None = None) -> None:
    ids = sorted(int(i) for i in tracks["id"].unique())
    frames_of = {int(i): f.to_numpy() for i, f in tracks.groupby("id")["frame"]}
    # fixed limits: autoscaling after each of thousands of bars dominates the run time
    ax.set_xlim(*xlim)
    ax.set_ylim(max(len(ids), 1) - 0.2, -0.8)  # first ID on top
    ax.set_autoscale_on(False)
    for y, tid in enumerate(ids):
        runs = frame_runs(frames_of[tid])
        ax.broken_barh([(s - 0.5, n) for s, n in runs], (y - 0.4, 0.8), facecolors=colours[tid])
    step = max(1, len(ids) // 40)  # keep tick labels readable with many IDs
    ax.set_yticks(range(0, len(ids), step))
    classes = classes or {}
    ax.set_yticklabels([f"{i} {classes[i]}" if classes.get(i) else str(i) for i in ids[::step]])
    ax.set_ylabel("track ID (class)" if classes else "track ID")
    ax.set_title(f"{title} ({len(ids)} IDs)")
    ax.grid(axis="x", alpha=0.3)


def gantt(before: pd.DataFrame, after: pd.DataFrame, out: str | Path,
          assignment: tuple[dict[int, int | None], dict[int, int | None]] | None = None,
          names: dict[int, str] | None = None, dpi: int = 120,
          merged_into: dict[int, int | None] | None = None,
          classes: tuple[dict[int, str], dict[int, str]] | None = None) -> Path:
    """Write the two-panel Gantt chart (paper Figure 10 a/b) as PNG.

    Bars are coloured by true object when ``assignment`` (before, after: ID -> gt ID) is
    given, else by ID; ``merged_into`` (before ID -> merged ID) then gives each original ID
    the colour of the merged ID that absorbed it. ``classes`` (before, after: ID -> the
    detector's class) labels each row "ID class".
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    out = Path(out)
    names = names or {}
    cmap = plt.get_cmap("tab10")
    handles = []
    colour_sets = []
    if assignment is not None:
        objs = sorted({g for a in assignment for g in a.values() if g is not None})
        obj_colour = {g: cmap(k % 10) for k, g in enumerate(objs)}
        grey = (0.6, 0.6, 0.6, 1.0)
        for a in assignment:
            colour_sets.append({i: obj_colour.get(g, grey) if g is not None else grey
                                for i, g in a.items()})
        if len(objs) <= 10:  # beyond that colours repeat and a legend would mislead
            handles = [Patch(color=obj_colour[g], label=names.get(g, f"object {g}"))
                       for g in objs]
            handles.append(Patch(color=grey, label=OTHER))
    else:
        tab20 = plt.get_cmap("tab20")
        grey = (0.6, 0.6, 0.6, 1.0)
        into = merged_into or {}
        colour_sets.append({
            int(i): (tab20(int(into[int(i)]) % 20) if into.get(int(i)) is not None
                     else grey if int(i) in into else tab20(int(i) % 20))
            for i in before["id"].unique()})
        colour_sets.append({int(i): tab20(int(i) % 20) for i in after["id"].unique()})

    n_rows = max(before["id"].nunique(), after["id"].nunique(), 1)
    height = min(3.0 + 0.22 * n_rows, 30.0)
    fig, axes = plt.subplots(1, 2, figsize=(13, height), sharex=True)
    try:
        frames = pd.concat([before["frame"], after["frame"]])
        xlim = (float(frames.min()) - 1, float(frames.max()) + 1) if len(frames) else (0.0, 1.0)
        classes = classes or ({}, {})
        _panel(axes[0], before, colour_sets[0], "(a) without correction", xlim, classes[0])
        _panel(axes[1], after, colour_sets[1], "(b) with correction", xlim, classes[1])
        for ax in axes:
            ax.set_xlabel("frame")
        if handles:
            fig.legend(handles=handles, loc="upper center", ncol=min(len(handles), 6),
                       frameon=False)
            fig.tight_layout(rect=(0, 0, 1, 0.95 if height > 4 else 0.9))
        else:
            fig.tight_layout()
        with atomic_path(out) as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
    finally:
        plt.close(fig)
    return out


def track_profiles(before: str | Path, after: str | Path, out: str | Path,
                   options: GanttOptions | None = None, gt: str | Path | None = None,
                   table: str | Path | None = None, names: str | Path | None = None
                   ) -> GanttResult:
    """Gantt chart of ``before``/``after`` tracks and, with ``table``, Table 9 (CSV at
    ``table``, Markdown beside it with suffix ``.md``).

    Without ``gt`` the table's objects are the merged IDs themselves (``id<N>``): it lists the
    original IDs each merged ID gathers, and its coverage columns are empty.
    """
    options = options or GanttOptions()
    before_df = check_one_box_per_id_and_frame(read_mot(before), before)
    after_df = check_one_box_per_id_and_frame(read_mot(after), after)
    gt_df = check_one_box_per_id_and_frame(read_gt_boxes(gt), gt) if gt is not None else None
    name_map = object_names(Path(gt) if gt else None, Path(names) if names else None)
    assignment = merged_into = None
    if gt_df is not None:
        assignment = (assign_ids(before_df, gt_df, options), assign_ids(after_df, gt_df, options))
    else:
        merged_into = assign_ids(before_df, after_df, options)
    png = gantt(before_df, after_df, out, assignment, name_map, options.dpi, merged_into,
                (track_classes(before), track_classes(after)))
    csv_path = md_path = None
    if table is not None:
        if gt_df is not None:
            tab = id_table(before_df, after_df, gt_df, name_map, options)
        else:
            tab = merged_id_table(before_df, after_df, options)
        csv_path = Path(table)
        md_path = csv_path.with_suffix(".md")
        with atomic_path(csv_path) as tmp:
            tab.to_csv(tmp, index=False, float_format="%.4f")
        with atomic_path(md_path) as tmp:
            tmp.write_text(table_markdown(tab))
        for r in tab.loc[(tab["object"] != OTHER) & tab["best_id_coverage"].notna()].itertuples(
                index=False):
            logger.info("%s: IDs before %s, after %s; best merged ID %s covers %.1f %% of %d frames",
                     r.object, r.ids_before or "-", r.ids_after or "-", r.best_id,
                     100 * r.best_id_coverage, r.frames_visible)
    return GanttResult(png, csv_path, md_path)


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--before", type=Path, required=True, help="tracks before merging (MOT text)")
    p.add_argument("--after", type=Path, required=True, help="merged tracks (MOT text)")
    p.add_argument("--out", type=Path, required=True, help="Gantt chart PNG")
    p.add_argument("--gt", type=Path, default=None,
                   help="ground truth: a gt folder or its gt.txt (MOTChallenge); without it the "
                        "bars are coloured by merged ID (default: none)")
    p.add_argument("--table", type=Path, default=None,
                   help="ID table CSV (paper Table 9; objects = merged IDs without --gt); Markdown "
                        "written beside it (default: none)")
    p.add_argument("--names", type=Path, default=None,
                   help="objects.json naming the gt IDs (default: objects.json beside --gt)")
    add_options(p, GanttOptions)


def run_cli(args: argparse.Namespace) -> int:
    res = track_profiles(args.before, args.after, args.out, from_args(GanttOptions, args),
                         gt=args.gt, table=args.table, names=args.names)
    print(f"wrote {res.gantt}" + (f", {res.table}, {res.markdown}" if res.table else ""))
    return 0
