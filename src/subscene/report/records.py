"""The records ``subscene tables`` reads, loaded and laid out as one tidy frame.

A *record* is one JSON per point cloud that gathers what every stage said about it (written
by :mod:`subscene.report.record`, the ``subscene record`` stage). Here they are read back,
turned into the frame of ``reconstruction.csv`` (one row per cloud) and ordered the way the
paper lists them. A stage that failed or was skipped shows up as NA with the reason of the
first failing stage, so the tables always fill.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from subscene.core.errors import InputError
from subscene.core.groundtruth import SUBJECT_ORDER
from subscene.report.record import ENGINES, RECORD_SCHEMA, integer

# Display order in tables: the pipeline's output first, then what it is compared with.
VARIANT_ORDER = ("masked", "masked_colmap", "raw", "controlled", "reference")
SCENE_ORDER = ("uncontrolled", "controlled", "multi", "orbit")

RECONSTRUCTION_COLUMNS = [
    "video", "object", "subject", "scene_kind", "variant", "engine",
    "n_points", "o2s", "mean", "sd", "mean_gt", "sd_gt",
    "scale_factor", "scale_error_mm", "scale_error_pct",
    "dense", "n_registered", "n_images", "status", "reason",
    # beyond the brief's list, still useful to a reader of the CSV
    "failed_stage", "n_points_sparse", "n_reference", "median", "p95", "max", "units",
    "registration_fitness", "registration_rmse", "mean_reprojection_error",
    "outside_fraction", "sparse_outside_fraction", "stationary_fraction", "near_fraction",
    "coverage_fraction", "matcher", "camera_model", "n_noisy", "n_clean",
]

COUNT_COLUMNS = ("n_points", "n_points_sparse", "n_reference", "n_registered", "n_images",
                 "n_noisy", "n_clean")

Record = dict[str, Any]


def load_record(path: Path) -> Record:
    path = Path(path)
    try:
        rec = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read record {path}: {exc}; rebuild it with `subscene record`") from exc
    if not isinstance(rec, dict) or rec.get("schema") != RECORD_SCHEMA:
        raise InputError(f"{path} is not a subscene record (schema {RECORD_SCHEMA}); "
                         "write it with `subscene record`")
    for key in ("video", "object", "subject", "scene_kind", "variant", "engine"):
        rec.setdefault(key, None)
    rec.setdefault("metrics", {})
    rec["_path"] = str(path)
    return rec


def record_row(rec: Record) -> dict[str, Any]:
    """The record as one tidy ``reconstruction.csv`` row (missing values → None)."""
    m = rec.get("metrics") or {}
    row = {k: rec.get(k) for k in ("video", "object", "subject", "scene_kind", "variant", "engine",
                                   "status", "reason", "failed_stage")}
    for key in RECONSTRUCTION_COLUMNS:
        if key not in row:
            row[key] = m.get(key)
    return {k: row[k] for k in RECONSTRUCTION_COLUMNS}


def records_frame(recs: Sequence[Record]) -> pd.DataFrame:
    """One row per record, the columns of ``reconstruction.csv``, in record order."""
    df = pd.DataFrame([record_row(r) for r in recs], columns=RECONSTRUCTION_COLUMNS)
    for col in COUNT_COLUMNS:  # counts stay integers in the CSV despite NA
        df[col] = pd.array([integer(v) for v in df[col]], dtype="Int64")
    return df


def read_id_table(path: Path) -> pd.DataFrame:
    """A video's ID table (the gantt stage's ids.csv) as text, cells as written."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"ID table {path} does not exist; pass the profiles stage's table9.csv")
    return pd.read_csv(path, dtype=str, keep_default_na=False)


# --------------------------------------------------------------------------- paper order


def paper_order(values: Iterable[Any], preferred: Sequence[str]) -> list[str]:
    """The distinct values, ``preferred`` ones first in that order, then the rest A–Z."""
    uniq = {str(v) for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))}
    return [p for p in preferred if p in uniq] + sorted(uniq - set(preferred))


def engines_of(frame: pd.DataFrame) -> list[str]:
    """The engines of the records (every known engine when there are none)."""
    return paper_order(frame["engine"], ENGINES) or list(ENGINES)


def subjects_of(frame: pd.DataFrame) -> list[str]:
    return paper_order(frame["subject"], SUBJECT_ORDER)


def sort_paper_order(df: pd.DataFrame, by: list[str], engines: Sequence[str]) -> pd.DataFrame:
    """Rows in the paper's order (scene, subject, variant, engine); unknown values last, A–Z."""
    orders = {"scene_kind": SCENE_ORDER, "subject": SUBJECT_ORDER, "variant": VARIANT_ORDER,
              "engine": tuple(engines)}

    def key(col: pd.Series) -> pd.Series:
        rank = {v: f"{i:03d}" for i, v in enumerate(orders.get(str(col.name), ()))}
        return col.map(lambda v: rank.get(v, f"999{v}"))

    return df.sort_values(by=by, key=key, kind="stable")


def pick(df: pd.DataFrame, **where: Any) -> pd.DataFrame:
    """The rows whose columns equal (or, for a list, are among) the given values."""
    mask = pd.Series(True, index=df.index)
    for key, value in where.items():
        if isinstance(value, list | tuple | set):
            mask &= df[key].isin(list(value))
        else:
            mask &= df[key] == value
    return df[mask]


def first_ok(df: pd.DataFrame) -> pd.Series | None:
    """The row to show for one table cell: an ok record before an NA one."""
    if df.empty:
        return None
    ok = df[df["status"] == "ok"]
    return (ok if not ok.empty else df).iloc[0]
