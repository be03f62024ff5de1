"""The paper's tables as tidy DataFrames, one pure function each (no files, no logging).

Each function takes the records (as loaded by :mod:`subscene.report.records`) or their frame
and returns the rows of one table's CSV; :mod:`subscene.report.layouts` renders each as the
paper lays it out. A cell without a cloud, or whose cloud failed, holds None (NA) with the
record's status and reason beside it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from subscene.core.groundtruth import PAPER_DIMENSION_SUBJECTS, SUBJECT_ORDER
from subscene.core.vocab import RECORD_VARIANTS
from subscene.report.markdown import NA
from subscene.report.record import DIMENSIONS, INTRINSIC_KEYS, integer, num
from subscene.report.records import (
    SCENE_ORDER,
    VARIANT_ORDER,
    Record,
    first_ok,
    paper_order,
    pick,
    sort_paper_order,
    subjects_of,
)

# Tables 5-7 column groups: (variant, label).
VARIANT_GROUPS = (
    ("masked", "Masked"),
    ("masked_colmap", "Masked (COLMAP mask)"),
    ("raw", "Raw"),
)


def reconstruction(frame: pd.DataFrame, engines: Sequence[str]) -> pd.DataFrame:
    """reconstruction.csv: every cloud, in the paper's order."""
    return sort_paper_order(frame, ["scene_kind", "subject", "video", "variant", "engine"], engines)


def reference_cleaning(frame: pd.DataFrame, recs: Sequence[Record],
                       engines: Sequence[str]) -> pd.DataFrame:
    """Table 2: points of each reference cloud before (noisy) and after (clean) background
    removal, with the count after each cleaning step."""
    ref = frame[frame["variant"] == "reference"]
    subjects = [s for s in subjects_of(frame) if s in set(ref["subject"])]
    steps = {(r.get("subject"), r.get("engine")): r.get("clean_steps") or {}
             for r in recs if r.get("variant") == "reference"}
    step_cols = ["n_after_plane", "n_after_outliers", "n_after_cluster"]
    rows = []
    for subject in subjects:
        for engine in engines:
            r = first_ok(pick(ref, subject=subject, engine=engine))
            rows.append({"subject": subject, "engine": engine,
                         "noisy": None if r is None else r["n_noisy"],
                         "clean": None if r is None else r["n_clean"],
                         **{c: steps.get((subject, engine), {}).get(c) for c in step_cols},
                         "status": NA if r is None else r["status"],
                         "reason": "no reference record" if r is None else r["reason"]})
    table = pd.DataFrame(rows, columns=["subject", "engine", "noisy", "clean", *step_cols,
                                        "status", "reason"])
    for c in ("noisy", "clean", *step_cols):
        table[c] = pd.array([integer(v) for v in table[c]], dtype="Int64")
    return table


def _dimension_records(recs: Sequence[Record]) -> dict[tuple[str, str], Record]:
    """(subject, engine) → record with dimensions, preferring the reference cloud."""
    chosen: dict[tuple[str, str], Record] = {}
    rank = {"reference": 0, "controlled": 1}
    for rec in sorted(recs, key=lambda r: (rank.get(r.get("variant"), 9), r.get("status") != "ok")):
        if rec.get("scene_kind") == "multi" or rec.get("variant") not in rank:
            continue
        if rec.get("dimensions") is None and rec.get("true_dimensions") is None:
            continue
        chosen.setdefault((rec["subject"], rec["engine"]), rec)
    return chosen


def dimension_errors(recs: Sequence[Record], engines: Sequence[str]) -> pd.DataFrame:
    """Table 3: true (manual) dimensions against those measured on the scaled reference cloud,
    one row per subject × dimension × engine, in millimetres."""
    chosen = _dimension_records(recs)
    rows: list[dict[str, Any]] = []
    for subject in paper_order((s for s, _ in chosen), SUBJECT_ORDER):
        true_dims = next((chosen[(subject, e)]["true_dimensions"] for e in engines
                          if (subject, e) in chosen and chosen[(subject, e)].get("true_dimensions")),
                         None) or {}
        for dim in DIMENSIONS:
            true = num(true_dims.get(dim))
            for engine in engines:
                rec = chosen.get((subject, engine))
                measured = num(((rec or {}).get("dimensions") or {}).get(dim))
                err = abs(measured - true) if measured is not None and true is not None else None
                rows.append({"subject": subject, "dimension": dim, "engine": engine,
                             "true_mm": true, "measured_mm": measured, "error_mm": err,
                             "variant": None if rec is None else rec.get("variant"),
                             "status": NA if rec is None else rec.get("status")})
    return pd.DataFrame(rows, columns=["subject", "dimension", "engine", "true_mm", "measured_mm",
                                       "error_mm", "variant", "status"])


def dimension_error_stats(errors: pd.DataFrame, engines: Sequence[str]) -> pd.DataFrame:
    """Table 4: mean dimension error and its SD per engine, over the paper's objects
    (``subjects`` = paper) and over every subject of Table 3 (``all``)."""
    # The paper's Tables 3 and 4 measure only these three (true dimensions of the others
    # were hard to take by hand); every subject is averaged in the second set.
    every = tuple(errors["subject"].drop_duplicates())
    rows = []
    for label, names in (("paper", PAPER_DIMENSION_SUBJECTS), ("all", every)):
        for engine in engines:
            sel = (errors["engine"] == engine) & errors["subject"].isin(names)
            errs = errors.loc[sel, "error_mm"].dropna().to_numpy(float)
            rows.append({"subjects": label, "engine": engine, "n": len(errs),
                         "mean_err_mm": float(errs.mean()) if len(errs) else None,
                         # population SD: it reproduces the paper's Table 4 from its Table 3
                         "sd_err_mm": float(errs.std(ddof=0)) if len(errs) else None})
    return pd.DataFrame(rows, columns=["subjects", "engine", "n", "mean_err_mm", "sd_err_mm"])


def _single_object(frame: pd.DataFrame) -> pd.DataFrame:
    return frame[(frame["scene_kind"] != "multi")
                 & frame["variant"].isin([v for v, _ in VARIANT_GROUPS])]


def compared_variants(frame: pd.DataFrame) -> list[tuple[str, str]]:
    """(variant, label) column groups of Tables 5–7: masked and raw always, the COLMAP-mask
    variant where it was built."""
    present = set(_single_object(frame)["variant"])
    return [(v, label) for v, label in VARIANT_GROUPS if v in present or v in ("masked", "raw")]


def cloud_accuracy(frame: pd.DataFrame, engine: str) -> pd.DataFrame:
    """Tables 5–7 (one per engine): each single-object cloud's Np, O2S and distance to the
    reference (mean, SD in mm), one row per scene kind × subject × variant."""
    single = _single_object(frame)
    # the paper's rows are the uncontrolled turntable videos; other kinds (orbit) follow,
    # labelled, so they never overwrite an uncontrolled cell
    kinds = paper_order(single["scene_kind"], SCENE_ORDER)
    row_keys = [(k, s) for k in kinds
                for s in paper_order(single.loc[single["scene_kind"] == k, "subject"], SUBJECT_ORDER)]
    variants = [v for v, _label in compared_variants(frame)]
    rows = []
    for kind, subject in row_keys:
        for variant in variants:
            r = first_ok(pick(single, scene_kind=kind, subject=subject, engine=engine,
                              variant=variant))
            rows.append({"scene_kind": kind, "subject": subject, "engine": engine,
                         "variant": variant,
                         **{k: (None if r is None else r[k]) for k in ("n_points", "o2s", "mean", "sd")},
                         "status": NA if r is None else r["status"],
                         "reason": "no record" if r is None else r["reason"]})
    return pd.DataFrame(rows, columns=["scene_kind", "subject", "engine", "variant", "n_points",
                                       "o2s", "mean", "sd", "status", "reason"])


def multi_object_variants(frame: pd.DataFrame) -> list[str]:
    """The variants of the multi-object scene's clouds (Table 8 shows them when several)."""
    return paper_order(frame.loc[frame["scene_kind"] == "multi", "variant"], VARIANT_ORDER)


def multi_object_accuracy(frame: pd.DataFrame, engines: Sequence[str]) -> pd.DataFrame:
    """Table 8: each object's cloud of the multi-object scene against its reference, per engine
    (only the clouds that have a record)."""
    multi = frame[frame["scene_kind"] == "multi"]
    variants = multi_object_variants(frame)
    rows = []
    for engine in engines:
        for subject in paper_order(multi["subject"], SUBJECT_ORDER):
            for variant in variants:
                r = first_ok(pick(multi, subject=subject, engine=engine, variant=variant))
                if r is not None:
                    rows.append({"engine": engine, "subject": subject, "object": r["object"],
                                 "variant": variant, "n_points": r["n_points"], "o2s": r["o2s"],
                                 "mean": r["mean"], "sd": r["sd"], "status": r["status"],
                                 "reason": r["reason"]})
    return pd.DataFrame(rows, columns=["engine", "subject", "object", "variant", "n_points", "o2s",
                                       "mean", "sd", "status", "reason"])


def id_table_names(id_tables: Sequence[Path]) -> list[tuple[str, str | None]]:
    """Table 9: (file name, video tag) of each ID table; the tag is None for a single table."""
    names: list[tuple[str, str | None]] = []
    used: set[str] = set()
    for i, src in enumerate(id_tables):
        src = Path(src)
        # results/{video}/ids.csv: the folder names the video
        tag = "".join(c if c.isalnum() or c in "-_" else "_" for c in (src.parent.name or src.stem))
        name = "table9" if len(id_tables) == 1 else f"table9_{tag}"
        if name in used:
            name = f"{name}_{i + 1}"
        used.add(name)
        names.append((name, None if len(id_tables) == 1 else tag))
    return names


INTRINSICS_COLUMNS = ["video", "subject", "variant", "engine", "model", "f_pix", *INTRINSIC_KEYS,
                      "width", "height", "status"]


def focal_px(intr: dict[str, Any]) -> float | None:
    """The focal length in pixels: f, else the mean of fx and fy, else whichever is given."""
    f = num(intr.get("f"))
    if f is not None:
        return f
    fx, fy = num(intr.get("fx")), num(intr.get("fy"))
    if fx is not None and fy is not None:
        return (fx + fy) / 2
    return fx if fx is not None else fy


def _intrinsics_row(rec: Record, engine: Any, intr: dict[str, Any]) -> dict[str, Any]:
    row = {"video": rec.get("video"), "subject": rec.get("subject"),
           "variant": rec.get("variant") if engine != "true" else None, "engine": engine,
           "model": intr.get("model"), "f_pix": focal_px(intr),
           "status": rec.get("status") if engine != "true" else "ok"}
    row.update({k: num(intr.get(k)) for k in (*INTRINSIC_KEYS, "width", "height")})
    return row


def camera_intrinsics(recs: Sequence[Record]) -> pd.DataFrame:
    """table10.csv: the intrinsics every cloud's engine estimated, then the generator's true
    camera once per video (engine ``true``)."""
    rows = [_intrinsics_row(rec, rec.get("engine"), rec["intrinsics"])
            for rec in recs if rec.get("intrinsics")]
    true_seen: set[str] = set()
    for rec in recs:
        ti = rec.get("true_intrinsics") or {}
        if ti and rec.get("video") not in true_seen:
            true_seen.add(rec.get("video"))
            rows.append(_intrinsics_row(rec, "true", ti))
    return pd.DataFrame(rows, columns=INTRINSICS_COLUMNS)


def intrinsics_clouds(recs: Sequence[Record], subject: str, variants: Sequence[str]
                      ) -> tuple[str | None, list[Record]]:
    """Table 10's clouds: the records of ``subject`` (else of the first subject that has
    intrinsics) in the first of ``variants`` found; (None, []) when no cloud has intrinsics."""
    usable = [r for r in recs if r.get("intrinsics") and r.get("scene_kind") != "multi"]
    for s in paper_order((r["subject"] for r in usable), [subject, *SUBJECT_ORDER]):
        for variant in variants:
            found = [r for r in usable if r["subject"] == s and r["variant"] == variant]
            if found:
                return s, found
    return None, []


def paper_intrinsics(clouds: Sequence[Record], engines: Sequence[str]) -> pd.DataFrame:
    """Table 10 as the paper shows it: one row per engine (the first of ``clouds`` of that
    engine; all None without one), then the generator's true camera where known."""
    cols = ["label", "model", "f_pix", "cx", "cy", "k1", "k2", "k3", "p1", "p2"]

    def row(label: str, intr: dict[str, Any] | None) -> dict[str, Any]:
        intr = intr or {}
        return {"label": label, "model": intr.get("model"), "f_pix": focal_px(intr),
                **{k: num(intr.get(k)) for k in cols[3:]}}

    rows = []
    for engine in engines:
        rec = next((r for r in clouds if r["engine"] == engine), None)
        rows.append(row(engine, rec.get("intrinsics") if rec else None))
    ti = next((r["true_intrinsics"] for r in clouds if r.get("true_intrinsics")), None)
    if ti:
        rows.append(row("true (generator)", ti))
    return pd.DataFrame(rows, columns=cols, dtype=object)


GT_ACCURACY_COLUMNS = ["video", "scene_kind", "subject", "variant", "engine", "mean_gt", "sd_gt",
                       "scale_error_pct", "status"]


def gt_accuracy(frame: pd.DataFrame, engines: Sequence[str]) -> pd.DataFrame:
    """Beyond the paper: every cloud against the generator's true mesh, with the scale check."""
    sub = sort_paper_order(frame[frame["variant"].isin(RECORD_VARIANTS)],
                           ["scene_kind", "subject", "variant", "engine"], engines)
    return sub[GT_ACCURACY_COLUMNS]


SCALE_PAIR_COLUMNS = ["video", "subject", "scene_kind", "variant", "engine", "name", "used_for",
                      "true_mm", "measured_mm", "error_mm", "error_pct", "n_views", "reproj_px"]


def scale_check(recs: Sequence[Record], engines: Sequence[str]) -> pd.DataFrame:
    """Beyond the paper (scale_pairs.csv): every measured pair of every cloud, those that set
    the scale and the held-out ones that check it."""
    rows = []
    for rec in recs:
        for pair in rec.get("scale_pairs") or []:
            if isinstance(pair, dict):
                rows.append({**{k: rec.get(k) for k in SCALE_PAIR_COLUMNS[:5]},
                             **{k: pair.get(k) for k in SCALE_PAIR_COLUMNS[5:]}})
    df = pd.DataFrame(rows, columns=SCALE_PAIR_COLUMNS)
    return sort_paper_order(df, ["scene_kind", "subject", "video", "variant", "engine"], engines)
