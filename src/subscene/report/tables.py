"""Records → the paper's tables (tidy CSV + Markdown) and figures (PNG).

A *record* is one JSON per point cloud that gathers what every stage said about it
(written by :mod:`subscene.report.record`, the ``subscene record`` stage);
:func:`build_tables` turns a list of records into ``reconstruction.csv`` (one tidy row per cloud), the paper's Tables 2–10,
Figure 11 and a ``summary.md``. A stage that failed or was skipped shows up as ``NA``
with the reason of the first failing stage, so the tables always fill.
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from subscene.core.atomic import atomic_path
from subscene.core.groundtruth import PAPER_DIMENSION_SUBJECTS, SUBJECT_ORDER
from subscene.core.options import add_options, from_args, opt, validate
from subscene.report.markdown import NA, fmt_f, fmt_g, fmt_np, layout, markdown_table
from subscene.report.record import DIMENSIONS, INTRINSIC_KEYS, VARIANTS
from subscene.report.record import integer as _int
from subscene.report.record import num as _num
from subscene.report.records import (
    SCENE_ORDER,
    VARIANT_ORDER,
    engines_of,
    first_ok,
    load_record,
    paper_order,
    pick,
    read_id_table,
    records_frame,
    sort_paper_order,
    subjects_of,
)

logger = logging.getLogger(__name__)

# Tables 5-7 column groups: (variant, label).
VARIANT_GROUPS = (
    ("masked", "Masked"),
    ("masked_colmap", "Masked (COLMAP mask)"),
    ("raw", "Raw"),
)

# --------------------------------------------------------------------------- writers


@dataclass(frozen=True)
class TablesOptions:
    """Which clouds feed the single-cloud tables and figures."""

    intrinsics_subject: str = "truck"
    """Table 10 subject (the paper: the truck in the controlled environment); another
    subject is used when it has no cloud"""
    cameras_subject: str = "truck"
    """Figure 11 subject (camera positions); another subject is used when it has no cloud"""
    camera_variants: tuple[str, ...] = opt(("controlled", "reference"), choices=VARIANTS)
    """variants tried in order for Table 10 and Figure 11"""

    def __post_init__(self) -> None:
        validate(self, "tables")


class _Writer:
    def __init__(self, tables_dir: Path) -> None:
        self.dir = Path(tables_dir)
        self.written: list[Path] = []
        self.sections: list[tuple[str, str, str]] = []  # (title, caption, markdown)

    def csv(self, name: str, df: pd.DataFrame) -> Path:
        path = self.dir / f"{name}.csv"
        with atomic_path(path) as tmp:
            df.to_csv(tmp, index=False, na_rep=NA)
        self.written.append(path)
        return path

    def md(self, name: str, title: str, caption: str, body: str) -> Path:
        path = self.dir / f"{name}.md"
        with atomic_path(path) as tmp:
            tmp.write_text(f"**{title}.** {caption}\n\n{body}")
        self.written.append(path)
        self.sections.append((title, caption, body))
        return path


def _table2(df: pd.DataFrame, recs: list[dict[str, Any]], engines: list[str],
            subjects: list[str], w: _Writer) -> None:
    ref = df[df["variant"] == "reference"]
    steps = {(r.get("subject"), r.get("engine")): r.get("clean_steps") or {}
             for r in recs if r.get("variant") == "reference"}
    step_cols = ["n_after_plane", "n_after_outliers", "n_after_cluster"]
    tidy, rows = [], []
    for subject in subjects:
        cells: list[str] = [subject.capitalize()]
        for engine in engines:
            r = first_ok(pick(ref, subject=subject, engine=engine))
            noisy = None if r is None else r["n_noisy"]
            clean = None if r is None else r["n_clean"]
            tidy.append({"subject": subject, "engine": engine, "noisy": noisy, "clean": clean,
                         **{c: steps.get((subject, engine), {}).get(c) for c in step_cols},
                         "status": NA if r is None else r["status"],
                         "reason": "no reference record" if r is None else r["reason"]})
            cells += [fmt_np(noisy), fmt_np(clean)]
        rows.append(cells)
    t2 = pd.DataFrame(tidy, columns=["subject", "engine", "noisy", "clean", *step_cols, "status",
                                     "reason"])
    for c in ("noisy", "clean", *step_cols):
        t2[c] = pd.array([_int(v) for v in t2[c]], dtype="Int64")
    w.csv("table2", t2)
    header = ["Object"] + [f"{e} {c}" for e in engines for c in ("Noisy", "Clean")]
    w.md("table2", "Table 2", "Number of points of the reference clouds before (Noisy) and after "
         "(Clean) background removal, per engine.", markdown_table(layout(header, rows)))


def _dimension_records(recs: list[dict[str, Any]]) -> dict[tuple[str, str], dict]:
    """(subject, engine) → record with dimensions, preferring the reference cloud."""
    chosen: dict[tuple[str, str], dict] = {}
    rank = {"reference": 0, "controlled": 1}
    for rec in sorted(recs, key=lambda r: (rank.get(r.get("variant"), 9), r.get("status") != "ok")):
        if rec.get("scene_kind") == "multi" or rec.get("variant") not in rank:
            continue
        if rec.get("dimensions") is None and rec.get("true_dimensions") is None:
            continue
        chosen.setdefault((rec["subject"], rec["engine"]), rec)
    return chosen


def _table3_4(recs: list[dict[str, Any]], engines: list[str], w: _Writer) -> pd.DataFrame:
    chosen = _dimension_records(recs)
    subjects = paper_order((s for s, _ in chosen), SUBJECT_ORDER)
    tidy: list[dict[str, Any]] = []
    rows: list[list[str]] = []
    for subject in subjects:
        true_dims = next((chosen[(subject, e)]["true_dimensions"] for e in engines
                          if (subject, e) in chosen and chosen[(subject, e)].get("true_dimensions")),
                         None) or {}
        for i, dim in enumerate(DIMENSIONS):
            true = _num(true_dims.get(dim))
            cells = [subject.capitalize() if i == 0 else "", dim.capitalize(), fmt_f(true)]
            for engine in engines:
                rec = chosen.get((subject, engine))
                measured = _num(((rec or {}).get("dimensions") or {}).get(dim))
                err = abs(measured - true) if measured is not None and true is not None else None
                tidy.append({"subject": subject, "dimension": dim, "engine": engine,
                             "true_mm": true, "measured_mm": measured, "error_mm": err,
                             "variant": None if rec is None else rec.get("variant"),
                             "status": NA if rec is None else rec.get("status")})
                cells += [fmt_f(measured), fmt_f(err)]
            rows.append(cells)
    t3 = pd.DataFrame(tidy, columns=["subject", "dimension", "engine", "true_mm", "measured_mm",
                                     "error_mm", "variant", "status"])
    w.csv("table3", t3)
    header = ["Object", "DIMS", "MM"] + [h for e in engines for h in (e, f"{e} Err")]
    w.md("table3", "Table 3", "True (manual, MM) dimensions against dimensions measured on the "
         "scaled reference clouds, per engine, in millimetres; Err = |measured − MM|.",
         markdown_table(layout(header, rows), n_label_cols=2))

    t4 = []
    # The paper's Tables 3 and 4 measure only these three (true dimensions of the others
    # were hard to take by hand); every subject is averaged in the second set.
    for label, names in (("paper", PAPER_DIMENSION_SUBJECTS), ("all", tuple(subjects))):
        for engine in engines:
            pick = (t3["engine"] == engine) & t3["subject"].isin(names)
            errs = t3.loc[pick, "error_mm"].dropna().to_numpy(float)
            t4.append({"subjects": label, "engine": engine, "n": len(errs),
                       "mean_err_mm": float(errs.mean()) if len(errs) else None,
                       # population SD: it reproduces the paper's Table 4 from its Table 3
                       "sd_err_mm": float(errs.std(ddof=0)) if len(errs) else None})
    t4df = pd.DataFrame(t4, columns=["subjects", "engine", "n", "mean_err_mm", "sd_err_mm"])
    w.csv("table4", t4df)
    paper = [r for r in t4 if r["subjects"] == "paper"]
    every = [r for r in t4 if r["subjects"] == "all"]
    rows4 = [["Mean Err"] + [fmt_f(r["mean_err_mm"], 3) for r in paper],
             ["Err SD"] + [fmt_f(r["sd_err_mm"], 3) for r in paper],
             ["Mean Err, all subjects"] + [fmt_f(r["mean_err_mm"], 3) for r in every],
             ["Err SD, all subjects"] + [fmt_f(r["sd_err_mm"], 3) for r in every]]
    w.md("table4", "Table 4", "Mean dimension error and its (population) standard deviation per "
         f"engine, in millimetres, over the paper's objects ({', '.join(PAPER_DIMENSION_SUBJECTS)})"
         " and over every subject.", markdown_table(layout([""] + engines, rows4)))
    return t3


def _variant_groups(df: pd.DataFrame) -> list[tuple[str, str]]:
    present = set(df["variant"])
    return [(v, label) for v, label in VARIANT_GROUPS if v in present or v in ("masked", "raw")]


def _table5_7(df: pd.DataFrame, engines: list[str], w: _Writer) -> None:
    single = df[(df["scene_kind"] != "multi") & df["variant"].isin([v for v, _ in VARIANT_GROUPS])]
    groups = _variant_groups(single)
    # the paper's rows are the uncontrolled turntable videos; other kinds (orbit) follow,
    # labelled, so they never overwrite an uncontrolled cell
    kinds = paper_order(single["scene_kind"], SCENE_ORDER)
    row_keys = [(k, s) for k in kinds
                for s in paper_order(single.loc[single["scene_kind"] == k, "subject"], SUBJECT_ORDER)]
    for number, engine in enumerate(engines, start=5):
        name = f"table{number}_{engine}"
        tidy, rows = [], []
        for kind, subject in row_keys:
            label = subject.capitalize() + ("" if kind == "uncontrolled" else f" ({kind})")
            cells = [label]
            for variant, _label in groups:
                r = first_ok(pick(single, scene_kind=kind, subject=subject, engine=engine,
                               variant=variant))
                vals = {k: (None if r is None else r[k]) for k in ("n_points", "o2s", "mean", "sd")}
                tidy.append({"scene_kind": kind, "subject": subject, "engine": engine,
                             "variant": variant, **vals,
                             "status": NA if r is None else r["status"],
                             "reason": "no record" if r is None else r["reason"]})
                cells += [fmt_np(vals["n_points"]), fmt_f(vals["o2s"]), fmt_f(vals["mean"]),
                          fmt_f(vals["sd"])]
            rows.append(cells)
        w.csv(name, pd.DataFrame(tidy, columns=["scene_kind", "subject", "engine", "variant",
                                                "n_points", "o2s", "mean", "sd", "status",
                                                "reason"]))
        header = ["Object"] + [f"{label} {m}" for _v, label in groups
                               for m in ("Np", "O2S", "Mean", "SD")]
        w.md(name, f"Table {number} ({engine})",
             f"{engine} engine: masked and raw clouds of the uncontrolled videos against the "
             "reference cloud; Np points, O2S = reference points / cloud points, Mean and SD of the "
             "cloud-to-cloud distance in millimetres.", markdown_table(layout(header, rows)))


def _table8(df: pd.DataFrame, engines: list[str], w: _Writer) -> None:
    multi = df[df["scene_kind"] == "multi"]
    variants = paper_order(multi["variant"], VARIANT_ORDER)
    show_variant = len(variants) > 1
    tidy, rows = [], []
    for engine in engines:
        first = True
        for subject in paper_order(multi["subject"], SUBJECT_ORDER):
            for variant in variants:
                r = first_ok(pick(multi, subject=subject, engine=engine, variant=variant))
                if r is None:
                    continue
                tidy.append({"engine": engine, "subject": subject, "object": r["object"],
                             "variant": variant, "n_points": r["n_points"], "o2s": r["o2s"],
                             "mean": r["mean"], "sd": r["sd"], "status": r["status"],
                             "reason": r["reason"]})
                cells = [engine if first else "", subject.capitalize()]
                cells += [variant] if show_variant else []
                cells += [fmt_np(r["n_points"]), fmt_f(r["o2s"]), fmt_f(r["mean"]), fmt_f(r["sd"])]
                rows.append(cells)
                first = False
    w.csv("table8", pd.DataFrame(tidy, columns=["engine", "subject", "object", "variant",
                                                "n_points", "o2s", "mean", "sd", "status",
                                                "reason"]))
    header = ["Engine", "Object"] + (["Variant"] if show_variant else []) + ["Np", "O2S", "Mean", "SD"]
    w.md("table8", "Table 8", "Multi-object scene: each object's cloud against its reference, "
         "per engine (distances in millimetres).",
         markdown_table(layout(header, rows), n_label_cols=3 if show_variant else 2))


def _table9(id_tables: Sequence[Path], w: _Writer) -> None:
    used: set[str] = set()
    for i, src in enumerate(id_tables):
        src = Path(src)
        df = read_id_table(src)
        # results/{video}/ids.csv: the folder names the video
        tag = "".join(c if c.isalnum() or c in "-_" else "_" for c in (src.parent.name or src.stem))
        name = "table9" if len(id_tables) == 1 else f"table9_{tag}"
        if name in used:
            name = f"{name}_{i + 1}"
        used.add(name)
        target = w.dir / f"{name}.csv"
        with atomic_path(target) as tmp:
            shutil.copyfile(src, tmp)
        w.written.append(target)
        header = [c.replace("_", " ").capitalize() for c in df.columns]
        w.md(name, "Table 9" if len(id_tables) == 1 else f"Table 9 ({tag})",
             "Track IDs of each object before and after the correction (merge).",
             markdown_table(df.set_axis(header, axis=1), n_label_cols=len(header)))


def _pick_records(recs: list[dict[str, Any]], subject: str, variants: Sequence[str],
                  want: str) -> tuple[str | None, list[dict[str, Any]]]:
    """Records of ``subject`` (else the first subject that has any) in the first variant found."""
    usable = [r for r in recs if r.get(want) and r.get("scene_kind") != "multi"]
    subjects = paper_order((r["subject"] for r in usable), [subject, *SUBJECT_ORDER])
    for s in subjects:
        for variant in variants:
            found = [r for r in usable if r["subject"] == s and r["variant"] == variant]
            if found:
                if s != subject:
                    logger.warning("no %s for subject %r; using %r", want, subject, s)
                return s, found
    return None, []


def _table10(recs: list[dict[str, Any]], engines: list[str], opts: TablesOptions,
             w: _Writer) -> None:
    cols = ["video", "subject", "variant", "engine", "model", "f_pix", *INTRINSIC_KEYS,
            "width", "height", "status"]
    tidy = []
    for rec in recs:
        intr = rec.get("intrinsics") or {}
        if intr:
            tidy.append(_intrinsics_row(rec, rec.get("engine"), intr))
    true_seen: set[str] = set()
    for rec in recs:
        ti = rec.get("true_intrinsics") or {}
        if ti and rec.get("video") not in true_seen:
            true_seen.add(rec.get("video"))
            tidy.append(_intrinsics_row(rec, "true", ti))
    w.csv("table10", pd.DataFrame(tidy, columns=cols))

    subject, chosen = _pick_records(recs, opts.intrinsics_subject, opts.camera_variants,
                                    "intrinsics")
    rows = []
    for engine in engines:
        rec = next((r for r in chosen if r["engine"] == engine), None)
        rows.append(_intrinsics_cells(engine, rec.get("intrinsics") if rec else None))
    ti = next((r["true_intrinsics"] for r in chosen if r.get("true_intrinsics")), None)
    if ti:
        rows.append(_intrinsics_cells("true (generator)", ti))
    header = ["Engine", "Model", "F [pix]", "Cx", "Cy", "K1", "K2", "K3", "P1", "P2"]
    what = f"the {subject} ({chosen[0]['variant']})" if chosen else "no cloud"
    w.md("table10", "Table 10", f"Camera intrinsics estimated by each engine for {what}; NA "
         "where the camera model has no such parameter. All clouds are in table10.csv.",
         markdown_table(layout(header, rows), n_label_cols=2))


def _focal(intr: dict[str, Any]) -> float | None:
    f = _num(intr.get("f"))
    if f is not None:
        return f
    fx, fy = _num(intr.get("fx")), _num(intr.get("fy"))
    if fx is not None and fy is not None:
        return (fx + fy) / 2
    return fx if fx is not None else fy


def _intrinsics_row(rec: dict[str, Any], engine: Any, intr: dict[str, Any]) -> dict[str, Any]:
    row = {"video": rec.get("video"), "subject": rec.get("subject"),
           "variant": rec.get("variant") if engine != "true" else None, "engine": engine,
           "model": intr.get("model"), "f_pix": _focal(intr),
           "status": rec.get("status") if engine != "true" else "ok"}
    row.update({k: _num(intr.get(k)) for k in (*INTRINSIC_KEYS, "width", "height")})
    return row


def _intrinsics_cells(label: str, intr: dict[str, Any] | None) -> list[str]:
    intr = intr or {}
    return [label, intr.get("model") or NA, fmt_g(_focal(intr))] + [
        fmt_g(intr.get(k)) for k in ("cx", "cy", "k1", "k2", "k3", "p1", "p2")]


def _gt_table(df: pd.DataFrame, engines: list[str], w: _Writer) -> None:
    """Beyond the paper: every cloud against the generator's true mesh."""
    sub = sort_paper_order(df[df["variant"].isin(VARIANTS)], ["scene_kind", "subject", "variant", "engine"],
                  engines)
    cols = ["video", "scene_kind", "subject", "variant", "engine", "mean_gt", "sd_gt",
            "scale_error_pct", "status"]
    w.csv("gt_accuracy", sub[cols])
    rows = [[r.scene_kind, r.subject, r.variant, r.engine, fmt_f(r.mean_gt), fmt_f(r.sd_gt),
             fmt_f(r.scale_error_pct)] for r in sub.itertuples(index=False)]
    w.md("gt_accuracy", "Ground-truth accuracy", "Beyond the paper: each scaled cloud against the "
         "generator's true mesh (mean and SD of the distance, mm) and the scale check on the "
         "held-out pair (% error).",
         markdown_table(layout(["Scene", "Object", "Variant", "Engine", "Mean GT", "SD GT",
                                "Scale err %"], rows), n_label_cols=4))


SCALE_PAIR_COLUMNS = ["video", "subject", "scene_kind", "variant", "engine", "name", "used_for",
                      "true_mm", "measured_mm", "error_mm", "error_pct", "n_views", "reproj_px"]


def _scale_pairs(recs: list[dict[str, Any]], engines: Sequence[str]) -> pd.DataFrame:
    """Beyond the paper: every measured pair of every cloud (scale and held-out check)."""
    rows = []
    for rec in recs:
        for pair in rec.get("scale_pairs") or []:
            if isinstance(pair, dict):
                rows.append({**{k: rec.get(k) for k in SCALE_PAIR_COLUMNS[:5]},
                             **{k: pair.get(k) for k in SCALE_PAIR_COLUMNS[5:]}})
    df = pd.DataFrame(rows, columns=SCALE_PAIR_COLUMNS)
    return sort_paper_order(df, ["scene_kind", "subject", "video", "variant", "engine"], engines)


def build_tables(records: Sequence[Path], tables_dir: Path, figures_dir: Path,
                 id_tables: Sequence[Path] = (), options: TablesOptions | None = None) -> list[Path]:
    """Write reconstruction.csv, Tables 2–10 (CSV + MD), figures and summary.md; return paths."""
    from subscene.report import figures  # matplotlib import is slow; only when tables are built

    opts = options or TablesOptions()
    recs = [load_record(p) for p in records]
    df = records_frame(recs)
    engines = engines_of(df)
    subjects = subjects_of(df)
    tables_dir, figures_dir = Path(tables_dir), Path(figures_dir)
    w = _Writer(tables_dir)

    w.csv("reconstruction", sort_paper_order(df, ["scene_kind", "subject", "video", "variant", "engine"],
                                    engines))
    _table2(df, recs, engines, [s for s in subjects if s in set(df.loc[df["variant"] == "reference",
                                                                  "subject"])], w)
    t3 = _table3_4(recs, engines, w)
    _table5_7(df, engines, w)
    _table8(df, engines, w)
    _table9(list(id_tables), w)
    _table10(recs, engines, opts, w)
    _gt_table(df, engines, w)
    w.csv("scale_pairs", _scale_pairs(recs, engines))
    orbit_df = figures.camera_orbits(recs)
    w.csv("camera_orbits", orbit_df)
    w.md("camera_orbits", "Camera orbits", "Beyond the paper: fit of each cloud's camera centres "
         "(mm after scaling) to a circle in its best plane — a turntable seen by a still camera "
         "should give a circle (axis ratio 1) at constant height.",
         markdown_table(layout(["Video", "Object", "Variant", "Engine", "Cameras", "Radius",
                                "Radius SD", "Axis ratio", "Height SD", "Units"],
                               [[r.video, r.subject, r.variant, r.engine, r.n_cameras,
                                 fmt_f(r.radius), fmt_f(r.radius_sd), fmt_f(r.axis_ratio, 3),
                                 fmt_f(r.height_sd), r.units]
                                for r in orbit_df.itertuples(index=False)]), n_label_cols=4))

    fig_paths = figures.write_figures(recs, df, t3, figures_dir, engines,
                                      subject=opts.cameras_subject, variants=opts.camera_variants)
    w.written += fig_paths
    w.written.append(_summary(w, fig_paths, tables_dir, len(recs)))
    logger.info("wrote %d tables/figures from %d records", len(w.written), len(recs))
    return w.written


def _summary(w: _Writer, fig_paths: list[Path], tables_dir: Path, n_records: int) -> Path:
    parts = ["# subscene results\n",
             f"{n_records} point clouds. Units: millimetres for every distance, dimension and "
             "camera position (clouds scaled with the measured pairs); Np is a point count "
             "(K = thousand, M = million); O2S = reference points / cloud points. NA: the stage "
             "failed or did not apply — reconstruction.csv gives the reason.\n"]
    for title, caption, body in w.sections:
        parts.append(f"## {title}\n\n{caption}\n\n{body}")
    if fig_paths:
        parts.append("## Figures\n")
        for p in fig_paths:
            rel = Path(os.path.relpath(p, tables_dir)).as_posix()
            parts.append(f"![{p.stem}]({rel})\n")
    path = tables_dir / "summary.md"
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(parts))
    return path


# --------------------------------------------------------------------------- CLI


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.description = "Build the paper's tables and figures from the records of the clouds."
    p.add_argument("records", nargs="*", type=Path,
                   help="record JSON files (one per cloud, from `subscene record`); none gives "
                        "tables with NA cells only")
    p.add_argument("--out-tables", type=Path, required=True, help="folder for CSV + Markdown tables")
    p.add_argument("--out-figures", type=Path, required=True, help="folder for PNG figures")
    p.add_argument("--id-table", type=Path, action="append", default=[],
                   help="a video's ID table (ids.csv of `subscene gantt`) for Table 9; repeatable")
    add_options(p, TablesOptions)


def run_cli(args: argparse.Namespace) -> int:
    build_tables(args.records, args.out_tables, args.out_figures, args.id_table,
                 from_args(TablesOptions, args))
    return 0
