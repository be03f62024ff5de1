"""``subscene record``: one JSON per point cloud gathering what every stage said about it.

The record is what the tables read: reconstruct's ``status.json`` and ``cameras.csv``, the
scale report, the evaluation (against the reference and, where it has them, the ground-truth
mesh's ``*_gt`` keys), the reference cleaning report with the measured dimensions, and the
ground truth's true dimensions and intrinsics. A stage that was given but failed, is missing or
unreadable makes the record ``status: "NA"`` with the reason of the first failing stage in
pipeline order; the numbers of the stages that worked are kept, so a cloud that reconstructed
but could not be compared with a reference still reports its point count. Every key is listed
in docs/contracts.md.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from subscene.core.atomic import atomic_path
from subscene.core.colmap_io import COLMAP_PARAMS
from subscene.core.errors import InputError
from subscene.core.groundtruth import DIMENSIONS, true_dimensions
from subscene.core.options import add_options, from_args, opt, validate
from subscene.core.vocab import ENGINES, RECORD_VARIANTS, SCENE_KINDS

logger = logging.getLogger(__name__)

RECORD_SCHEMA = "subscene.record/1"

# Stages in pipeline order: the record's reason is the first of these that failed.
STAGES = ("reconstruct", "cameras", "scale", "evaluate_ref", "evaluate_gt", "clean", "dimensions")
INTRINSIC_KEYS = ("f", "fx", "fy", "cx", "cy", "k1", "k2", "k3", "p1", "p2")


@dataclass(frozen=True)
class RecordOptions:
    """Which cloud the record describes."""

    video: str = opt(metavar="NAME")
    """video name (the sample sheet's `video`)"""
    object: str = opt(metavar="ID")
    """object folder of the cloud, e.g. id1 ('reference' for a reference cloud)"""
    variant: str = opt(choices=RECORD_VARIANTS)
    """which cloud of the object"""
    engine: str = opt(choices=ENGINES)
    """reconstruction engine"""
    scene_kind: str = opt(choices=SCENE_KINDS)
    """the video's role in the sample sheet"""
    subject: str = ""
    """what the object is (truck, car, ...); '' = the object's subject in --objects"""
    no_reference: str = ""
    """why the cloud has no reference to be compared with; the reference-based values
    (C2C mean/SD, O2S) are then NA with this reason, the others stay filled"""

    def __post_init__(self) -> None:
        validate(self, "record")


@dataclass(frozen=True)
class RecordInputs:
    """Stage outputs of one cloud; ``None`` = the stage does not apply to it."""

    recon_status: Path | None = None
    """reconstruct's status.json"""
    cameras: Path | None = None
    """reconstruct's cameras.csv (camera centres, SfM units)"""
    scale: Path | None = None
    """scale's scale.json"""
    eval: Path | None = None
    """evaluate's eval.json (against the reference; *_gt keys against the true mesh)"""
    clean: Path | None = None
    """the reference's clean.json (cleaning steps and the upright dimensions)"""
    objects: Path | None = None
    """the video's objects.csv (the subject of the object, when --subject is not given)"""
    gt: Path | None = None
    """ground-truth folder: objects.json (true dimensions), camera.json (true intrinsics)"""


# --------------------------------------------------------------------------- reading stages


def num(value: Any) -> float | None:
    """A finite float or None (None, 'NA', NaN, junk all become None)."""
    if value is None or isinstance(value, bool):
        return None
    try:
        out = float(value)
    except (TypeError, ValueError):
        return None
    return out if math.isfinite(out) else None


def integer(value: Any) -> int | None:
    out = num(value)
    return None if out is None else int(round(out))


def is_ok(data: dict[str, Any], key: str = "status") -> bool:
    return str(data.get(key, "ok")).lower() == "ok"


def _load_stage(path: Path | None, stage: str) -> tuple[dict[str, Any] | None, str | None]:
    """(data, failure) of a JSON stage report; ``path=None``: the stage does not apply."""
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
    if not is_ok(data):
        return data, f"{stage}: {data.get('reason') or 'status ' + str(data.get('status'))}"
    return data, None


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
        return {k: num(value.get(k)) for k in DIMENSIONS}
    if isinstance(value, list | tuple) and len(value) == 3:
        return dict(zip(DIMENSIONS, (num(v) for v in value), strict=True))
    return None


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
        out.update(zip(COLMAP_PARAMS[model], (num(p) for p in params), strict=False))
    elif isinstance(params, dict):
        data = {**data, **params}
    for key, value in data.items():
        k = str(key).lower()
        if k == "k":
            k = "k1"
        if k in INTRINSIC_KEYS or k in ("width", "height"):
            out[k] = num(value)
    if model:
        out["model"] = model
    return out


def read_cameras(path: Path | None) -> tuple[dict[str, Any] | None, str | None]:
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


def subject_from_objects(objects_csv: Path, obj: str) -> str:
    """The ``subject`` column of ``obj`` in a video's objects.csv."""
    try:
        table = pd.read_csv(objects_csv, dtype=str, keep_default_na=False)
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read {objects_csv}: {exc}; pass the objects stage's objects.csv") from exc
    rows = table[table.get("object", pd.Series(dtype=str)) == obj]
    if rows.empty or "subject" not in table.columns:
        raise InputError(f"{objects_csv} has no object {obj!r} with a subject column; "
                         "give --subject or the objects.csv of the cloud's video")
    return str(rows["subject"].iloc[0])


def _true_intrinsics(gt: Path | None, video: str) -> dict[str, Any]:
    camera = Path(gt) / "camera.json" if gt is not None else None
    if camera is None or not camera.is_file():
        return {}
    data, failure = _load_stage(camera, "true_intrinsics")
    if failure:
        logger.warning("%s; Table 10 will have no true row for %s", failure, video)
    return parse_intrinsics(data)


# --------------------------------------------------------------------------- the record


def _metrics(recon: dict, recon_raw: dict, ev: dict, gt: dict, scl: dict, cln: dict,
             variant: str) -> dict[str, Any]:
    n_points = integer(recon.get("n_points"))
    if n_points is None:
        n_points = integer(ev.get("n_points"))
    n_clean = integer(cln.get("n_output"))
    if variant == "reference" and n_clean is not None:
        n_points = n_clean  # the reference cloud is what cleaning kept
    n_reference = integer(ev.get("n_reference"))
    o2s = num(ev.get("o2s"))
    if o2s is None and n_reference is not None and n_points:
        o2s = n_reference / n_points
    reg = ev.get("registration") or {}
    return {
        "n_points": n_points,
        "n_points_sparse": integer(recon.get("n_points_sparse")),
        # how many images registered is worth reporting even when reconstruction failed
        "n_images": integer(recon_raw.get("n_images")),
        "n_registered": integer(recon_raw.get("n_registered")),
        "dense": recon.get("dense"),
        "matcher": recon.get("matcher"),
        "camera_model": recon.get("camera_model") or (recon.get("intrinsics") or {}).get("model"),
        "mean_reprojection_error": num(recon.get("mean_reprojection_error")),
        # consistency beside ok: registered views alone let a smeared model pass
        "outside_fraction": num((recon.get("dense_stereo") or {}).get("outside_fraction")),
        "sparse_outside_fraction": num(recon.get("sparse_outside_fraction")),
        # what made a set NA before mapping: kept, like n_registered, when it failed
        "stationary_fraction": num(recon_raw.get("stationary_fraction")),
        "near_fraction": num(ev.get("near_fraction")),
        "coverage_fraction": num(ev.get("coverage_fraction")),
        "n_reference": n_reference,
        "o2s": o2s,
        "mean": num(ev.get("mean")),
        "sd": num(ev.get("sd")),
        "median": num(ev.get("median")),
        "p95": num(ev.get("p95")),
        "max": num(ev.get("max")),
        "units": ev.get("units") or gt.get("units") or scl.get("units"),
        "registration_fitness": num(reg.get("fitness")),
        "registration_rmse": num(reg.get("rmse")),
        "mean_gt": num(gt.get("mean_gt")),
        "sd_gt": num(gt.get("sd_gt")),
        "scale_factor": num(scl.get("scale_factor")),
        "scale_error_mm": num(scl.get("holdout_error_mm")),
        "scale_error_pct": num(scl.get("holdout_error_pct")),
        "n_noisy": integer(cln.get("n_input")),
        "n_clean": n_clean,
    }


def build_record(inputs: RecordInputs, options: RecordOptions) -> dict[str, Any]:
    """The record of one cloud (a dict, see docs/contracts.md)."""
    subject = options.subject
    if not subject and inputs.objects is not None:
        subject = subject_from_objects(inputs.objects, options.object)

    files = {"reconstruct": inputs.recon_status, "scale": inputs.scale,
             "evaluate_ref": inputs.eval, "clean": inputs.clean}
    loaded = {name: _load_stage(path, name) for name, path in files.items()}
    failures = {name: failure for name, (_, failure) in loaded.items() if failure}
    # a failed stage's numbers (e.g. n_points 0) are not measurements
    data = {name: (d or {}) if name not in failures else {} for name, (d, _) in loaded.items()}
    sources: dict[str, str | None] = {name: None if p is None else str(p) for name, p in files.items()}
    if inputs.recon_status is None:
        failures["reconstruct"] = "reconstruct: no status.json was given"
    if options.no_reference:
        failures["evaluate_ref"] = f"evaluate_ref: {options.no_reference}"

    cams, cam_failure = read_cameras(inputs.cameras)
    sources["cameras"] = None if inputs.cameras is None else str(inputs.cameras)
    if cam_failure:
        failures["cameras"] = cam_failure

    # The one eval.json holds the ground-truth comparison too, with its own status; a
    # reference was measured against the true mesh by its cleaning stage (clean.json).
    gt_source = "clean" if options.variant == "reference" else "evaluate_ref"
    ev_raw = loaded[gt_source][0] or {}
    gt: dict[str, Any] = {}
    sources["evaluate_gt"] = None
    # (eval.json lists every key; they are null when no mesh was given)
    if ev_raw.get("status_gt") is not None or ev_raw.get("mean_gt") is not None:
        sources["evaluate_gt"] = sources[gt_source]
        if is_ok(ev_raw, "status_gt"):
            gt = ev_raw
        else:
            failures["evaluate_gt"] = f"evaluate_gt: {ev_raw.get('reason_gt') or 'status NA'}"

    # The cleaning stage measured the reference upright; that box is Table 3's measurement.
    cln = data["clean"]
    raw_dims = cln.get("dimensions")
    dims = parse_dimensions(raw_dims)
    sources["dimensions"] = None if raw_dims is None else sources["clean"]
    if isinstance(raw_dims, dict) and not is_ok(raw_dims):
        failures["dimensions"] = f"dimensions: {raw_dims.get('reason') or 'status NA'}"
    elif raw_dims is not None and dims is None:
        failures["dimensions"] = "dimensions: no length/width/height given"

    recon = data["reconstruct"]
    camera_model = recon.get("camera_model") or (recon.get("intrinsics") or {}).get("model")
    first = next((s for s in STAGES if s in failures), None)
    return {
        "schema": RECORD_SCHEMA,
        "video": options.video,
        "object": options.object,
        "subject": subject,
        "scene_kind": options.scene_kind,
        "variant": options.variant,
        "engine": options.engine,
        "status": "NA" if first else "ok",
        "reason": failures[first] if first else None,
        "failed_stage": first,
        "units": "mm",
        "metrics": _metrics(recon, loaded["reconstruct"][0] or {}, data["evaluate_ref"], gt,
                            data["scale"], cln, options.variant),
        "intrinsics": parse_intrinsics(recon.get("intrinsics"), camera_model) or None,
        "true_intrinsics": _true_intrinsics(inputs.gt, options.video) or None,
        "dimensions": dims,
        "true_dimensions": true_dimensions(inputs.gt, subject) if subject else None,
        "scale_pairs": data["scale"].get("pairs") or [],
        "clean_steps": {k: integer(v) for k, v in cln.items()
                        if k.startswith("n_") and not k.endswith("_gt")} or None,
        "cameras": cams,
        "stages": {s: ("NA" if s in failures else ("absent" if sources.get(s) is None else "ok"))
                   for s in STAGES},
        "failures": [failures[s] for s in STAGES if s in failures],
        "sources": sources,
    }


def write_record(out: Path, inputs: RecordInputs, options: RecordOptions) -> Path:
    """Build the record of one cloud, write it to ``out`` (JSON) and return ``out``."""
    record = build_record(inputs, options)
    out = Path(out)
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(record, indent=1, allow_nan=False) + "\n")
    logger.info("record %s: %s %s %s %s -> %s%s", out, options.video, record["subject"],
                options.variant, options.engine, record["status"],
                f" ({record['reason']})" if record["reason"] else "")
    return out


# --------------------------------------------------------------------------- CLI


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.description = ("Gather one cloud's stage outputs into its record (JSON), what "
                     "`subscene tables` reads. Omit the inputs that do not apply.")
    p.add_argument("--out", type=Path, required=True, help="record JSON to write")
    add_options(p, RecordOptions)
    add_options(p, RecordInputs, group="stage outputs")


def run_cli(args: argparse.Namespace) -> int:
    write_record(args.out, from_args(RecordInputs, args), from_args(RecordOptions, args))
    return 0
