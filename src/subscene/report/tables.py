"""Records → the paper's tables (tidy CSV + Markdown) and figures (PNG).

A *record* is one JSON per point cloud that gathers what every stage said about it
(reconstruct status, cameras, scale report, evaluations, reference cleaning, dimensions).
The workflow writes one with :func:`make_record`; :func:`build_tables` turns a list of
records into ``reconstruction.csv`` (one tidy row per cloud), the paper's Tables 2–10,
Figure 11 and a ``summary.md``. A stage that failed or was skipped shows up as ``NA``
with the reason of the first failing stage, so the tables always fill.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import shutil
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from subscene.core.atomic import atomic_path
from subscene.core.colmap_io import COLMAP_PARAMS
from subscene.core.errors import ConfigError, InputError
from subscene.core.groundtruth import SUBJECT_ORDER, read_objects_json

logger = logging.getLogger(__name__)

RECORD_SCHEMA = "subscene.record/1"
VARIANTS = ("raw", "masked", "masked_colmap", "controlled", "reference")
ENGINES = ("incremental", "global")
# Stages in pipeline order: the record's reason is the first of these that failed.
STAGES = ("reconstruct", "cameras", "scale", "evaluate_ref", "evaluate_gt", "clean", "dimensions")
# Display order in tables: the pipeline's output first, then what it is compared with.
VARIANT_ORDER = ("masked", "masked_colmap", "raw", "controlled", "reference")
SCENE_ORDER = ("uncontrolled", "controlled", "multi", "orbit")
DIMENSIONS = ("length", "width", "height")
NA = "NA"

# Tables 5-7 column groups: (variant, label).
VARIANT_GROUPS = (
    ("masked", "Masked"),
    ("masked_colmap", "Masked (COLMAP mask)"),
    ("raw", "Raw"),
)

INTRINSIC_KEYS = ("f", "fx", "fy", "cx", "cy", "k1", "k2", "k3", "p1", "p2")

RECONSTRUCTION_COLUMNS = [
    "video", "object", "subject", "scene_kind", "variant", "engine",
    "n_points", "o2s", "mean", "sd", "mean_gt", "sd_gt",
    "scale_factor", "scale_error_mm", "scale_error_pct",
    "dense", "n_registered", "n_images", "status", "reason",
    # beyond the brief's list, still useful to a reader of the CSV
    "failed_stage", "n_points_sparse", "n_reference", "median", "p95", "max", "units",
    "registration_fitness", "registration_rmse", "mean_reprojection_error", "matcher",
    "camera_model", "n_noisy", "n_clean",
]

COUNT_COLUMNS = ("n_points", "n_points_sparse", "n_reference", "n_registered", "n_images",
                 "n_noisy", "n_clean")

# --------------------------------------------------------------------------- records


def _is_ok(data: dict[str, Any]) -> bool:
    status = data.get("status", "ok")
    return str(status).lower() == "ok"


def _load_json_stage(path: Path | None, stage: str) -> tuple[dict[str, Any] | None, str | None]:
    """(data, failure). ``path=None`` means the stage does not apply to this cloud."""
    if path is None:
        return None, None
    path = Path(path)
    if not path.is_file():
        return None, f"{stage}: {path} was not written"
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        return None, f"{stage}: {path} is not readable JSON ({exc})"
    if not isinstance(data, dict):
        return None, f"{stage}: {path} holds {type(data).__name__}, expected a JSON object"
    if not _is_ok(data):
        return data, f"{stage}: {data.get('reason') or 'status ' + str(data.get('status'))}"
    return data, None


def _num(value: Any) -> float | None:
    """A finite float or None (None, 'NA', NaN, junk all become None)."""
    if value is None or isinstance(value, bool):
        return None
    try:
        out = float(value)
    except (TypeError, ValueError):
        return None
    return out if math.isfinite(out) else None


def _int(value: Any) -> int | None:
    out = _num(value)
    return None if out is None else int(round(out))


def parse_dimensions(value: Any) -> dict[str, float | None] | None:
    """{length, width, height} from a dict, a nested dict or an [L, W, H] list; else None."""
    if value is None:
        return None
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, dict):
        for key in ("dimensions", "dims", "dimensions_mm", "size_mm", "size"):
            if key in value and value[key] is not None:
                return parse_dimensions(value[key])
        if not any(k in value for k in DIMENSIONS):
            return None
        return {k: _num(value.get(k)) for k in DIMENSIONS}
    if isinstance(value, list | tuple) and len(value) == 3:
        return dict(zip(DIMENSIONS, (_num(v) for v in value), strict=True))
    return None


def _dims_as_dict(value: Any) -> dict[str, Any]:
    """A dataclass/object with length/width/height, or an [L, W, H] sequence/array, as a dict."""
    if all(hasattr(value, k) for k in DIMENSIONS):
        out = {k: getattr(value, k) for k in DIMENSIONS}
        for k in ("status", "reason"):
            if hasattr(value, k):
                out[k] = getattr(value, k)
        return out
    try:
        seq = [float(v) for v in np.asarray(value, dtype=float).ravel()]
    except (TypeError, ValueError):
        return {"status": "NA", "reason": f"unreadable dimensions {value!r}"}
    if len(seq) != 3:
        return {"status": "NA", "reason": f"expected [L, W, H], got {len(seq)} values"}
    return dict(zip(DIMENSIONS, seq, strict=True))


def true_dimensions_from_objects(objects_json: Path, subject: str) -> dict[str, float | None]:
    """The generator's ``size_mm`` of the object named ``subject`` in ``gt/objects.json``."""
    for obj in read_objects_json(objects_json).values():
        if (obj.name == subject or str(obj.gt_id) == subject) and obj.size_mm is not None:
            return dict(zip(DIMENSIONS, obj.size_mm, strict=True))
    raise InputError(f"{objects_json} has no object named {subject!r} with a size_mm [L, W, H]")


def parse_intrinsics(data: dict[str, Any] | None, model: str | None = None) -> dict[str, Any]:
    """Normalise an intrinsics dict to lower-case keys f/fx/fy/cx/cy/k1/k2/k3/p1/p2.

    Accepts COLMAP-style ``{"model", "params": [...]}``, a single radial ``k`` and
    upper-case names; values that a model lacks stay absent (rendered NA).
    """
    if not data:
        return {}
    out: dict[str, Any] = {}
    model = str(data.get("model") or model or "").upper() or None
    params = data.get("params")
    if isinstance(params, list | tuple) and model in COLMAP_PARAMS:
        out.update(zip(COLMAP_PARAMS[model], (_num(p) for p in params), strict=False))
    elif isinstance(params, dict):
        data = {**data, **params}
    for key, value in data.items():
        k = str(key).lower()
        if k == "k":
            k = "k1"
        if k in INTRINSIC_KEYS or k in ("width", "height"):
            out[k] = _num(value)
    if model:
        out["model"] = model
    return out


def _read_cameras(path: Path | None) -> tuple[dict[str, Any] | None, str | None]:
    """Camera centres (SfM units) from cameras.csv, in image-name order."""
    if path is None:
        return None, None
    path = Path(path)
    if not path.is_file():
        return None, f"cameras: {path} was not written"
    try:
        df = pd.read_csv(path)
    except (OSError, ValueError) as exc:
        return None, f"cameras: {path} is not a readable CSV ({exc})"
    if df.empty:
        return {"images": [], "centres": [], "units": "sfm"}, None
    if {"cx_world", "cy_world", "cz_world"} <= set(df.columns):
        centres = df[["cx_world", "cy_world", "cz_world"]].to_numpy(float)
    elif {"qw", "qx", "qy", "qz", "tx", "ty", "tz"} <= set(df.columns):
        centres = np.array([_centre_from_pose(r) for r in df.itertuples(index=False)])
    else:
        return None, f"cameras: {path} has neither cx_world,cy_world,cz_world nor qw..tz columns"
    images = df["image"].astype(str).tolist() if "image" in df.columns else [
        str(i) for i in range(len(df))]
    order = np.argsort(np.array(images, dtype=object), kind="stable")
    return {
        "images": [images[i] for i in order],
        "centres": [[float(v) for v in centres[i]] for i in order],
        "units": "sfm",
    }, None


def _centre_from_pose(row: Any) -> list[float]:
    """Camera centre C = -R^T t of a cam_from_world pose (COLMAP quaternion w, x, y, z)."""
    w, x, y, z = row.qw, row.qx, row.qy, row.qz
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    rot = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    return (-rot.T @ np.array([row.tx, row.ty, row.tz], float)).tolist()


def make_record(
    out: Path,
    *,
    video: str,
    object: str,
    subject: str,
    scene_kind: str,
    variant: str,
    engine: str,
    recon_status: Path | None,
    cameras: Path | None = None,
    scale: Path | None = None,
    eval_ref: Path | None = None,
    eval_gt: Path | None = None,
    clean: Path | None = None,
    dimensions: dict | Path | Any | None = None,
    true_dimensions: dict | Sequence[float] | None = None,
    true_intrinsics: dict | Path | None = None,
) -> Path:
    """Gather one cloud's stage outputs into ``out`` (JSON) and return ``out``.

    An input passed as ``None`` does not apply to this cloud (e.g. no ``eval_ref`` for the
    reference itself). An input that was given but is missing, unreadable or has
    ``status != "ok"`` makes the record ``status: "NA"`` with the reason of the first
    failing stage (pipeline order); values from the stages that did work are kept, so a
    cloud that reconstructed but failed to register still reports its Np.
    """
    if variant not in VARIANTS:
        raise ConfigError(f"variant {variant!r} is not one of {', '.join(VARIANTS)}")
    if not engine:
        raise ConfigError("engine is empty; pass the reconstruction engine (incremental/global)")

    failures: dict[str, str] = {}
    sources: dict[str, str | None] = {}

    def stage(name: str, path: Path | None) -> dict[str, Any] | None:
        sources[name] = None if path is None else str(path)
        data, failure = _load_json_stage(path, name)
        if failure:
            failures[name] = failure
            return None  # a failed stage's numbers (e.g. n_points 0) are not measurements
        return data

    recon_raw, _ = _load_json_stage(recon_status, "reconstruct")
    recon = stage("reconstruct", recon_status) or {}
    if recon_status is None:
        failures["reconstruct"] = "reconstruct: no status.json was given"
    sources["cameras"] = None if cameras is None else str(cameras)
    cams, cam_failure = _read_cameras(cameras)
    if cam_failure:
        failures["cameras"] = cam_failure
    scl = stage("scale", scale) or {}
    ev = stage("evaluate_ref", eval_ref) or {}
    gt = stage("evaluate_gt", eval_gt) or {}
    cln = stage("clean", clean) or {}

    dims: dict[str, float | None] | None = None
    if dimensions is not None and not isinstance(dimensions, dict | str | Path):
        dimensions = _dims_as_dict(dimensions)
    if isinstance(dimensions, dict):
        sources["dimensions"] = "inline"
        dims = parse_dimensions(dimensions)
        if not _is_ok(dimensions):
            failures["dimensions"] = f"dimensions: {dimensions.get('reason') or 'status NA'}"
        elif dims is None:
            failures["dimensions"] = "dimensions: no length/width/height given"
    elif dimensions is not None:
        raw_dims = stage("dimensions", Path(dimensions))
        dims = parse_dimensions(raw_dims)
        if raw_dims is not None and dims is None and "dimensions" not in failures:
            failures["dimensions"] = f"dimensions: {dimensions} has no length/width/height"
    else:
        sources["dimensions"] = None

    if isinstance(true_intrinsics, str | Path):
        ti_data, ti_failure = _load_json_stage(Path(true_intrinsics), "true_intrinsics")
        if ti_failure:
            logger.warning("%s; Table 10 will have no true row for %s", ti_failure, video)
        true_intr = parse_intrinsics(ti_data)
    else:
        true_intr = parse_intrinsics(true_intrinsics)

    camera_model = recon.get("camera_model") or (recon.get("intrinsics") or {}).get("model")
    intrinsics = parse_intrinsics(recon.get("intrinsics"), camera_model)

    n_points = _int(recon.get("n_points"))
    if n_points is None:
        n_points = _int(ev.get("n_points"))
    n_noisy = _int(cln.get("n_input"))
    n_clean = _int(cln.get("n_output"))
    if variant == "reference" and n_clean is not None:
        n_points = n_clean  # the reference cloud is what cleaning kept
    n_reference = _int(ev.get("n_reference"))
    o2s = _num(ev.get("o2s"))
    if o2s is None and n_reference is not None and n_points:
        o2s = n_reference / n_points
    reg = ev.get("registration") or {}

    metrics = {
        "n_points": n_points,
        "n_points_sparse": _int(recon.get("n_points_sparse")),
        # how many images registered is worth reporting even when reconstruction failed
        "n_images": _int((recon_raw or {}).get("n_images")),
        "n_registered": _int((recon_raw or {}).get("n_registered")),
        "dense": recon.get("dense"),
        "matcher": recon.get("matcher"),
        "camera_model": camera_model,
        "mean_reprojection_error": _num(recon.get("mean_reprojection_error")),
        "n_reference": n_reference,
        "o2s": o2s,
        "mean": _num(ev.get("mean")),
        "sd": _num(ev.get("sd")),
        "median": _num(ev.get("median")),
        "p95": _num(ev.get("p95")),
        "max": _num(ev.get("max")),
        "units": ev.get("units") or gt.get("units") or scl.get("units"),
        "registration_fitness": _num(reg.get("fitness")),
        "registration_rmse": _num(reg.get("rmse")),
        "mean_gt": _num(gt.get("mean_gt", gt.get("mean"))),
        "sd_gt": _num(gt.get("sd_gt", gt.get("sd"))),
        "scale_factor": _num(scl.get("scale_factor")),
        "scale_error_mm": _num(scl.get("holdout_error_mm")),
        "scale_error_pct": _num(scl.get("holdout_error_pct")),
        "n_noisy": n_noisy,
        "n_clean": n_clean,
    }
    first = next((s for s in STAGES if s in failures), None)
    record = {
        "schema": RECORD_SCHEMA,
        "video": video,
        "object": object,
        "subject": subject,
        "scene_kind": scene_kind,
        "variant": variant,
        "engine": engine,
        "status": "NA" if first else "ok",
        "reason": failures[first] if first else None,
        "failed_stage": first,
        "units": "mm",
        "metrics": metrics,
        "intrinsics": intrinsics or None,
        "true_intrinsics": true_intr or None,
        "dimensions": dims,
        "true_dimensions": parse_dimensions(true_dimensions),
        "scale_pairs": scl.get("pairs") or [],
        "clean_steps": {k: _int(v) for k, v in cln.items() if k.startswith("n_")} or None,
        "cameras": cams,
        "stages": {s: ("NA" if s in failures else ("absent" if sources.get(s) is None else "ok"))
                   for s in STAGES},
        "failures": [failures[s] for s in STAGES if s in failures],
        "sources": sources,
    }
    out = Path(out)
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(record, indent=1, allow_nan=False) + "\n")
    logger.info("record %s: %s %s %s %s → %s", out, video, subject, variant, engine,
                record["status"])
    return out


def load_record(path: Path) -> dict[str, Any]:
    path = Path(path)
    try:
        rec = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read record {path}: {exc}; rebuild it with make_record") from exc
    if not isinstance(rec, dict) or rec.get("schema") != RECORD_SCHEMA:
        raise InputError(f"{path} is not a subscene record (schema {RECORD_SCHEMA}); "
                         "write it with subscene.report.tables.make_record or `subscene tables --make-record`")
    for key in ("video", "object", "subject", "scene_kind", "variant", "engine"):
        rec.setdefault(key, None)
    rec.setdefault("metrics", {})
    rec["_path"] = str(path)
    return rec


def record_row(rec: dict[str, Any]) -> dict[str, Any]:
    """The record as one tidy ``reconstruction.csv`` row (missing values → None)."""
    m = rec.get("metrics") or {}
    row = {k: rec.get(k) for k in ("video", "object", "subject", "scene_kind", "variant", "engine",
                                   "status", "reason", "failed_stage")}
    for key in RECONSTRUCTION_COLUMNS:
        if key not in row:
            row[key] = m.get(key)
    return {k: row[k] for k in RECONSTRUCTION_COLUMNS}


# --------------------------------------------------------------------------- formatting


def fmt_np(n: Any) -> str:
    """Point counts like the paper: 812, 133.1 K, 1.04 M."""
    v = _num(n)
    if v is None:
        return NA
    if abs(v) < 1e3:
        return f"{int(round(v))}"
    if abs(v) < 1e6:
        return f"{v / 1e3:.1f} K"
    return f"{v / 1e6:.2f} M"


def fmt_f(value: Any, digits: int = 2) -> str:
    v = _num(value)
    return NA if v is None else f"{v:.{digits}f}"


def fmt_g(value: Any) -> str:
    """Intrinsics span 1e-4 … 1e3: four significant digits."""
    v = _num(value)
    return NA if v is None else f"{v:.4g}"


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[Any]],
                   n_label_cols: int = 1) -> str:
    """A GitHub Markdown table; label columns left-aligned, values right-aligned."""
    def cell(v: Any) -> str:
        s = NA if v is None or (isinstance(v, float) and math.isnan(v)) else str(v)
        return s.replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(cell(h) for h in header) + " |",
             "|" + "|".join(":---" if i < n_label_cols else "---:" for i in range(len(header))) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _order(values: Iterable[Any], preferred: Sequence[str]) -> list[str]:
    uniq = {str(v) for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))}
    return [p for p in preferred if p in uniq] + sorted(uniq - set(preferred))


# --------------------------------------------------------------------------- writers


@dataclass
class TablesOptions:
    """Which clouds feed the single-cloud tables and figures."""

    intrinsics_subject: str = "truck"
    """Table 10 subject (the paper: the truck in the controlled environment)."""
    cameras_subject: str = "truck"
    """Figure 11 subject."""
    camera_variants: tuple[str, ...] = ("controlled", "reference")
    """Variants tried in order for Table 10 and Figure 11."""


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


def _pick(df: pd.DataFrame, **where: Any) -> pd.DataFrame:
    mask = pd.Series(True, index=df.index)
    for key, value in where.items():
        if isinstance(value, list | tuple | set):
            mask &= df[key].isin(list(value))
        else:
            mask &= df[key] == value
    return df[mask]


def _one(df: pd.DataFrame) -> pd.Series | None:
    """The row to show for one table cell: an ok record before an NA one."""
    if df.empty:
        return None
    ok = df[df["status"] == "ok"]
    return (ok if not ok.empty else df).iloc[0]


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
            r = _one(_pick(ref, subject=subject, engine=engine))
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
         "(Clean) background removal, per engine.", markdown_table(header, rows))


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
    subjects = _order((s for s, _ in chosen), SUBJECT_ORDER)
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
         markdown_table(header, rows, n_label_cols=2))

    t4 = []
    for engine in engines:
        errs = t3.loc[t3["engine"] == engine, "error_mm"].dropna().to_numpy(float)
        t4.append({"engine": engine, "n": len(errs),
                   "mean_err_mm": float(errs.mean()) if len(errs) else None,
                   # population SD: it reproduces the paper's Table 4 from its Table 3
                   "sd_err_mm": float(errs.std(ddof=0)) if len(errs) else None})
    t4df = pd.DataFrame(t4, columns=["engine", "n", "mean_err_mm", "sd_err_mm"])
    w.csv("table4", t4df)
    rows4 = [["Mean Err"] + [fmt_f(r["mean_err_mm"], 3) for r in t4],
             ["Err SD"] + [fmt_f(r["sd_err_mm"], 3) for r in t4]]
    w.md("table4", "Table 4", "Mean dimension error and its (population) standard deviation per "
         "engine, in millimetres.", markdown_table([""] + engines, rows4))
    return t3


def _variant_groups(df: pd.DataFrame) -> list[tuple[str, str]]:
    present = set(df["variant"])
    return [(v, label) for v, label in VARIANT_GROUPS if v in present or v in ("masked", "raw")]


def _table5_7(df: pd.DataFrame, engines: list[str], w: _Writer) -> None:
    single = df[(df["scene_kind"] != "multi") & df["variant"].isin([v for v, _ in VARIANT_GROUPS])]
    groups = _variant_groups(single)
    # the paper's rows are the uncontrolled turntable videos; other kinds (orbit) follow,
    # labelled, so they never overwrite an uncontrolled cell
    kinds = _order(single["scene_kind"], SCENE_ORDER)
    row_keys = [(k, s) for k in kinds
                for s in _order(single.loc[single["scene_kind"] == k, "subject"], SUBJECT_ORDER)]
    for number, engine in enumerate(engines, start=5):
        name = f"table{number}_{engine}"
        tidy, rows = [], []
        for kind, subject in row_keys:
            label = subject.capitalize() + ("" if kind == "uncontrolled" else f" ({kind})")
            cells = [label]
            for variant, _label in groups:
                r = _one(_pick(single, scene_kind=kind, subject=subject, engine=engine,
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
             "cloud-to-cloud distance in millimetres.", markdown_table(header, rows))


def _table8(df: pd.DataFrame, engines: list[str], w: _Writer) -> None:
    multi = df[df["scene_kind"] == "multi"]
    variants = _order(multi["variant"], VARIANT_ORDER)
    show_variant = len(variants) > 1
    tidy, rows = [], []
    for engine in engines:
        first = True
        for subject in _order(multi["subject"], SUBJECT_ORDER):
            for variant in variants:
                r = _one(_pick(multi, subject=subject, engine=engine, variant=variant))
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
         markdown_table(header, rows, n_label_cols=3 if show_variant else 2))


def _table9(id_tables: Sequence[Path], w: _Writer) -> None:
    used: set[str] = set()
    for i, src in enumerate(id_tables):
        src = Path(src)
        if not src.is_file():
            raise InputError(f"ID table {src} does not exist; pass the profiles stage's table9.csv")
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
        df = pd.read_csv(src, dtype=str, keep_default_na=False)
        header = [c.replace("_", " ").capitalize() for c in df.columns]
        w.md(name, "Table 9" if len(id_tables) == 1 else f"Table 9 ({tag})",
             "Track IDs of each object before and after the correction (merge).",
             markdown_table(header, df.itertuples(index=False), n_label_cols=len(header)))


def _pick_records(recs: list[dict[str, Any]], subject: str, variants: Sequence[str],
                  want: str) -> tuple[str | None, list[dict[str, Any]]]:
    """Records of ``subject`` (else the first subject that has any) in the first variant found."""
    usable = [r for r in recs if r.get(want) and r.get("scene_kind") != "multi"]
    subjects = _order((r["subject"] for r in usable), [subject, *SUBJECT_ORDER])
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
         markdown_table(header, rows, n_label_cols=2))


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
    sub = _sorted(df[df["variant"].isin(VARIANTS)], ["scene_kind", "subject", "variant", "engine"],
                  engines)
    cols = ["video", "scene_kind", "subject", "variant", "engine", "mean_gt", "sd_gt",
            "scale_error_pct", "status"]
    w.csv("gt_accuracy", sub[cols])
    rows = [[r.scene_kind, r.subject, r.variant, r.engine, fmt_f(r.mean_gt), fmt_f(r.sd_gt),
             fmt_f(r.scale_error_pct)] for r in sub.itertuples(index=False)]
    w.md("gt_accuracy", "Ground-truth accuracy", "Beyond the paper: each scaled cloud against the "
         "generator's true mesh (mean and SD of the distance, mm) and the scale check on the "
         "held-out pair (% error).",
         markdown_table(["Scene", "Object", "Variant", "Engine", "Mean GT", "SD GT", "Scale err %"],
                        rows, n_label_cols=4))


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
    return _sorted(df, ["scene_kind", "subject", "video", "variant", "engine"], engines)


def _sorted(df: pd.DataFrame, by: list[str], engines: Sequence[str]) -> pd.DataFrame:
    """Rows in the paper's order (scene, subject, variant, engine); unknown values last, A–Z."""
    orders = {"scene_kind": SCENE_ORDER, "subject": SUBJECT_ORDER, "variant": VARIANT_ORDER,
              "engine": tuple(engines)}

    def key(col: pd.Series) -> pd.Series:
        rank = {v: f"{i:03d}" for i, v in enumerate(orders.get(str(col.name), ()))}
        return col.map(lambda v: rank.get(v, f"999{v}"))

    return df.sort_values(by=by, key=key, kind="stable")


def build_tables(records: Sequence[Path], tables_dir: Path, figures_dir: Path,
                 id_tables: Sequence[Path] = (), options: TablesOptions | None = None) -> list[Path]:
    """Write reconstruction.csv, Tables 2–10 (CSV + MD), figures and summary.md; return paths."""
    from subscene.report import figures  # matplotlib import is slow; only when tables are built

    opts = options or TablesOptions()
    recs = [load_record(p) for p in records]
    rows = [record_row(r) for r in recs]
    df = pd.DataFrame(rows, columns=RECONSTRUCTION_COLUMNS)
    for col in COUNT_COLUMNS:  # counts stay integers in the CSV despite NA
        df[col] = pd.array([_int(v) for v in df[col]], dtype="Int64")
    engines = _order(df["engine"], ENGINES) or list(ENGINES)
    subjects = _order(df["subject"], SUBJECT_ORDER)
    tables_dir, figures_dir = Path(tables_dir), Path(figures_dir)
    w = _Writer(tables_dir)

    w.csv("reconstruction", _sorted(df, ["scene_kind", "subject", "video", "variant", "engine"],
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
         markdown_table(["Video", "Object", "Variant", "Engine", "Cameras", "Radius", "Radius SD",
                         "Axis ratio", "Height SD", "Units"],
                        [[r.video, r.subject, r.variant, r.engine, r.n_cameras, fmt_f(r.radius),
                          fmt_f(r.radius_sd), fmt_f(r.axis_ratio, 3), fmt_f(r.height_sd), r.units]
                         for r in orbit_df.itertuples(index=False)], n_label_cols=4))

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
    p.description = ("Build the paper's tables and figures from records, or (with --make-record) "
                     "write one record from a cloud's stage outputs.")
    p.add_argument("records", nargs="*", type=Path, help="record JSON files (one per cloud)")
    p.add_argument("--out-tables", type=Path, help="folder for CSV + Markdown tables")
    p.add_argument("--out-figures", type=Path, help="folder for PNG figures")
    p.add_argument("--id-table", type=Path, action="append", default=[],
                   help="profiles ID table (Table 9) to copy; repeatable")
    p.add_argument("--intrinsics-subject", default="truck", help="Table 10 subject")
    p.add_argument("--cameras-subject", default="truck", help="Figure 11 subject")
    g = p.add_argument_group("one record (--make-record)")
    g.add_argument("--make-record", type=Path, metavar="OUT.json", help="write a record and exit")
    for name, text in (("video", "video name (sample sheet)"),
                       ("object", "object folder, e.g. id1"),
                       ("subject", "what the object is (truck, car, …)"),
                       ("scene-kind", "controlled | uncontrolled | multi | orbit"),
                       ("variant", " | ".join(VARIANTS)),
                       ("engine", "incremental | global")):
        g.add_argument(f"--{name}", help=text)
    for name, text in (("recon-status", "reconstruct's status.json"),
                       ("cameras", "reconstruct's cameras.csv"),
                       ("scale", "scale report JSON"),
                       ("eval-ref", "evaluation against the reference cloud (JSON)"),
                       ("eval-gt", "evaluation against the ground-truth mesh (JSON)"),
                       ("clean", "reference cleaning report (clean.json)"),
                       ("dimensions", "JSON with length/width/height in mm"),
                       ("true-intrinsics", "the generator's gt/camera.json")):
        g.add_argument(f"--{name}", type=Path, help=f"{text}; omit where it does not apply")
    g.add_argument("--true-dimensions",
                   help="L,W,H in mm, or the scene's gt/objects.json (matched by --subject)")


def _true_dims_arg(value: str | None, subject: str) -> dict[str, float | None] | None:
    if not value:
        return None
    parts = value.split(",")
    if len(parts) == 3:
        try:
            return dict(zip(DIMENSIONS, (float(x) for x in parts), strict=True))
        except ValueError:
            pass
    return true_dimensions_from_objects(Path(value), subject)


def run_cli(args: argparse.Namespace) -> int:
    if args.make_record:
        missing = [n for n in ("video", "object", "subject", "scene_kind", "variant", "engine")
                   if not getattr(args, n)]
        if missing:
            raise ConfigError("--make-record needs " + ", ".join(f"--{m.replace('_', '-')}"
                                                                 for m in missing))
        make_record(args.make_record, video=args.video, object=args.object, subject=args.subject,
                    scene_kind=args.scene_kind, variant=args.variant, engine=args.engine,
                    recon_status=args.recon_status, cameras=args.cameras, scale=args.scale,
                    eval_ref=args.eval_ref, eval_gt=args.eval_gt, clean=args.clean,
                    dimensions=args.dimensions,
                    true_dimensions=_true_dims_arg(args.true_dimensions, args.subject),
                    true_intrinsics=args.true_intrinsics)
        return 0
    if not args.records:
        raise ConfigError("give record JSON files (or --make-record OUT.json)")
    if not args.out_tables or not args.out_figures:
        raise ConfigError("--out-tables DIR and --out-figures DIR are required")
    build_tables(args.records, args.out_tables, args.out_figures, args.id_table,
                 TablesOptions(intrinsics_subject=args.intrinsics_subject,
                               cameras_subject=args.cameras_subject))
    return 0
