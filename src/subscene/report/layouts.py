"""The paper's layout of each table: its tidy DataFrame (:mod:`subscene.report.paper_tables`)
shaped into the rows and columns the paper prints, with its title and caption.

The columns come from the arguments (engines, variants), not from the rows, so a table with
no cloud still has its header and NA-only body.
"""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from subscene.core.groundtruth import PAPER_DIMENSION_SUBJECTS
from subscene.report.markdown import NA, Section, fmt_f, fmt_g, fmt_np, layout, markdown_table


def _groups(table: pd.DataFrame, keys: list[str]):
    """(key, rows) of ``table`` in the order the keys first appear."""
    return table.groupby(keys, sort=False, dropna=False)


def reference_cleaning_section(table: pd.DataFrame, engines: Sequence[str]) -> Section:
    """Table 2: a row per subject, Noisy and Clean point counts per engine."""
    header = ["Object"] + [f"{e} {c}" for e in engines for c in ("Noisy", "Clean")]
    rows = []
    for subject, by_engine in _groups(table, ["subject"]):
        cells = [subject[0].capitalize()]
        for engine in engines:
            r = by_engine[by_engine["engine"] == engine].iloc[0]
            cells += [fmt_np(r["noisy"]), fmt_np(r["clean"])]
        rows.append(cells)
    return Section("Table 2", "Number of points of the reference clouds before (Noisy) and after "
                   "(Clean) background removal, per engine.",
                   markdown_table(layout(header, rows)))


def dimension_errors_section(table: pd.DataFrame, engines: Sequence[str]) -> Section:
    """Table 3: a row per subject × dimension (the subject named once), the true value (MM),
    then the measured value and its error per engine."""
    header = ["Object", "DIMS", "MM"] + [h for e in engines for h in (e, f"{e} Err")]
    rows, previous = [], None
    for (subject, dim), by_engine in _groups(table, ["subject", "dimension"]):
        cells = [subject.capitalize() if subject != previous else "", dim.capitalize(),
                 fmt_f(by_engine["true_mm"].iloc[0])]
        for engine in engines:
            r = by_engine[by_engine["engine"] == engine].iloc[0]
            cells += [fmt_f(r["measured_mm"]), fmt_f(r["error_mm"])]
        rows.append(cells)
        previous = subject
    return Section("Table 3", "True (manual, MM) dimensions against dimensions measured on the "
                   "scaled reference clouds, per engine, in millimetres; Err = |measured − MM|.",
                   markdown_table(layout(header, rows), n_label_cols=2))


def dimension_error_stats_section(table: pd.DataFrame, engines: Sequence[str]) -> Section:
    """Table 4: mean error and SD rows over the paper's objects, then over every subject."""
    def stat(subjects: str, column: str) -> list[str]:
        sel = table[table["subjects"] == subjects]
        return [fmt_f(sel.loc[sel["engine"] == e, column].iloc[0], 3) for e in engines]

    rows = [["Mean Err", *stat("paper", "mean_err_mm")],
            ["Err SD", *stat("paper", "sd_err_mm")],
            ["Mean Err, all subjects", *stat("all", "mean_err_mm")],
            ["Err SD, all subjects", *stat("all", "sd_err_mm")]]
    return Section("Table 4", "Mean dimension error and its (population) standard deviation per "
                   f"engine, in millimetres, over the paper's objects "
                   f"({', '.join(PAPER_DIMENSION_SUBJECTS)}) and over every subject.",
                   markdown_table(layout(["", *engines], rows)))


def cloud_accuracy_section(table: pd.DataFrame, number: int, engine: str,
                           variants: Sequence[tuple[str, str]]) -> Section:
    """Tables 5–7: a row per subject (other scene kinds labelled), Np, O2S, Mean and SD per
    variant group."""
    header = ["Object"] + [f"{label} {m}" for _v, label in variants
                           for m in ("Np", "O2S", "Mean", "SD")]
    rows = []
    for (kind, subject), by_variant in _groups(table, ["scene_kind", "subject"]):
        cells = [subject.capitalize() + ("" if kind == "uncontrolled" else f" ({kind})")]
        for variant, _label in variants:
            r = by_variant[by_variant["variant"] == variant].iloc[0]
            cells += [fmt_np(r["n_points"]), fmt_f(r["o2s"]), fmt_f(r["mean"]), fmt_f(r["sd"])]
        rows.append(cells)
    return Section(f"Table {number} ({engine})",
                   f"{engine} engine: masked and raw clouds of the uncontrolled videos against the "
                   "reference cloud; Np points, O2S = reference points / cloud points, Mean and SD "
                   "of the cloud-to-cloud distance in millimetres.",
                   markdown_table(layout(header, rows)))


def multi_object_accuracy_section(table: pd.DataFrame, show_variant: bool) -> Section:
    """Table 8: a row per engine × object (the engine named once), the variant when several."""
    header = ["Engine", "Object"] + (["Variant"] if show_variant else []) + ["Np", "O2S", "Mean",
                                                                             "SD"]
    rows, previous = [], None
    for r in table.itertuples(index=False):
        cells = [r.engine if r.engine != previous else "", r.subject.capitalize()]
        cells += [r.variant] if show_variant else []
        cells += [fmt_np(r.n_points), fmt_f(r.o2s), fmt_f(r.mean), fmt_f(r.sd)]
        rows.append(cells)
        previous = r.engine
    return Section("Table 8", "Multi-object scene: each object's cloud against its reference, "
                   "per engine (distances in millimetres).",
                   markdown_table(layout(header, rows), n_label_cols=3 if show_variant else 2))


def ids_per_object_section(table: pd.DataFrame, tag: str | None) -> Section:
    """Table 9: the ID table as the gantt stage wrote it, headers in words."""
    shown = table.set_axis([c.replace("_", " ").capitalize() for c in table.columns], axis=1)
    return Section("Table 9" if tag is None else f"Table 9 ({tag})",
                   "Track IDs of each object before and after the correction (merge).",
                   markdown_table(shown, n_label_cols=len(shown.columns)))


def paper_intrinsics_section(table: pd.DataFrame, what: str) -> Section:
    """Table 10: a row per engine (then the true camera), ``what``: whose cameras they are."""
    header = ["Engine", "Model", "F [pix]", "Cx", "Cy", "K1", "K2", "K3", "P1", "P2"]
    rows = [[r["label"], r["model"] or NA, *(fmt_g(r[c]) for c in table.columns[2:])]
            for _, r in table.iterrows()]
    return Section("Table 10", f"Camera intrinsics estimated by each engine for {what}; NA "
                   "where the camera model has no such parameter. All clouds are in table10.csv.",
                   markdown_table(layout(header, rows), n_label_cols=2))


def gt_accuracy_section(table: pd.DataFrame) -> Section:
    rows = [[r.scene_kind, r.subject, r.variant, r.engine, fmt_f(r.mean_gt), fmt_f(r.sd_gt),
             fmt_f(r.scale_error_pct)] for r in table.itertuples(index=False)]
    return Section("Ground-truth accuracy", "Beyond the paper: each scaled cloud against the "
                   "generator's true mesh (mean and SD of the distance, mm) and the scale check on "
                   "the held-out pair (% error).",
                   markdown_table(layout(["Scene", "Object", "Variant", "Engine", "Mean GT",
                                          "SD GT", "Scale err %"], rows), n_label_cols=4))


def camera_orbits_section(table: pd.DataFrame) -> Section:
    rows = [[r.video, r.subject, r.variant, r.engine, r.n_cameras, fmt_f(r.radius),
             fmt_f(r.radius_sd), fmt_f(r.axis_ratio, 3), fmt_f(r.height_sd), r.units]
            for r in table.itertuples(index=False)]
    return Section("Camera orbits", "Beyond the paper: fit of each cloud's camera centres "
                   "(mm after scaling) to a circle in its best plane — a turntable seen by a still "
                   "camera should give a circle (axis ratio 1) at constant height.",
                   markdown_table(layout(["Video", "Object", "Variant", "Engine", "Cameras",
                                          "Radius", "Radius SD", "Axis ratio", "Height SD",
                                          "Units"], rows), n_label_cols=4))
