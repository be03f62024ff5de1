"""Ground truth of a generated (or hand-labelled) scene, read in one place.

A ground-truth folder holds ``gt.txt`` (MOTChallenge gt: ``frame,id,left,top,width,height,
flag,class,visibility``) and, for generated scenes, ``objects.json`` naming each gt ID::

    {"1": {"name": "truck", "mesh": "meshes/truck.ply", "size_mm": [71.0, 31.0, 26.0]}, ...}

Stages accept either the folder or its ``gt.txt``; :func:`gt_files` resolves both. Rows with
flag 0 are "ignore" boxes in MOTChallenge and are dropped here, so objects, gantt and metrics
score against the same boxes.

Policy for ``objects.json``: a missing file means "no names" (hand-labelled gt.txt has none);
a file that is there but malformed is an InputError naming it, never silently no names.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from subscene.core.errors import InputError
from subscene.core.mot import read_gt

# The paper's objects, in the order its tables list them; other subjects follow by name.
SUBJECT_ORDER = ("truck", "car", "airplane", "broccoli", "banana")
# The objects whose dimensions the paper measured by hand (its Tables 3 and 4).
PAPER_DIMENSION_SUBJECTS = ("truck", "car", "airplane")
DIMENSIONS = ("length", "width", "height")


@dataclass(frozen=True)
class GroundTruthObject:
    gt_id: int
    name: str
    size_mm: tuple[float, float, float] | None
    """bounding-box length, width, height of the mesh in millimetres (None: not given)"""
    mesh: str | None
    """mesh path relative to the gt folder (None: not given)"""


def gt_files(gt: str | Path) -> tuple[Path, Path]:
    """``(gt.txt, objects.json)`` of a gt folder or of a gt.txt path; neither need exist."""
    gt = Path(gt)
    if gt.is_dir() or gt.suffix == "":
        return gt / "gt.txt", gt / "objects.json"
    return gt, gt.parent / "objects.json"


def read_gt_boxes(gt: str | Path) -> pd.DataFrame:
    """The gt boxes that count (flag != 0) of a gt folder or gt.txt, sorted by frame and id.

    A missing gt.txt is an InputError: a user who passes ground truth expects it to be used.
    """
    path, _ = gt_files(gt)
    if not path.is_file():
        raise InputError(f"ground truth not found: {path} (give the gt folder or its gt.txt)")
    boxes = read_gt(path)
    return boxes.loc[boxes["flag"] != 0].reset_index(drop=True)


def _size(value: object, path: Path, key: str) -> tuple[float, float, float] | None:
    if value is None:
        return None
    try:
        size = tuple(float(v) for v in value)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        size = ()
    if len(size) != 3 or not all(math.isfinite(v) and v > 0 for v in size):
        raise InputError(f"{path}: object {key} has size_mm {value!r}; expected three positive "
                         f"numbers [length, width, height] in mm")
    return size  # type: ignore[return-value]


def read_objects_json(path: str | Path) -> dict[int, GroundTruthObject]:
    """gt ID -> object from an ``objects.json``; InputError naming the file when malformed.

    Values may also be bare names (``{"1": "truck"}``), as hand-written files often are.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"object names file not found: {path}")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path} is not valid JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise InputError(f'{path}: expected {{"1": {{"name": "truck", ...}}, ...}}, '
                         f"got a {type(data).__name__}")
    objects: dict[int, GroundTruthObject] = {}
    for key, entry in data.items():
        try:
            gt_id = int(key)
        except ValueError:
            raise InputError(f"{path}: key {key!r} is not a gt ID (an integer as in gt.txt)") from None
        if isinstance(entry, str):
            entry = {"name": entry}
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str) or not entry["name"]:
            raise InputError(f'{path}: object {key} needs a "name" string, got {entry!r}')
        mesh = entry.get("mesh")
        objects[gt_id] = GroundTruthObject(gt_id, entry["name"], _size(entry.get("size_mm"), path, key),
                                           str(mesh) if mesh is not None else None)
    return objects


def read_objects(gt: str | Path | None) -> dict[int, GroundTruthObject]:
    """The objects of a gt folder (or of the folder of a gt.txt); {} where it has no
    objects.json or no gt is given."""
    if gt is None:
        return {}
    _, path = gt_files(gt)
    return read_objects_json(path) if path.is_file() else {}


def object_names(gt: str | Path | None) -> dict[int, str]:
    """gt ID -> name; {} without an objects.json."""
    return {i: o.name for i, o in read_objects(gt).items()}


def true_dimensions(gt_dir: str | Path | None, subject: str) -> dict[str, float] | None:
    """The generator's size of ``subject`` as ``{length, width, height}`` in mm.

    None where there is no gt folder, no objects.json, no object named ``subject`` or no
    size_mm for it (real footage has no truth: its tables say NA); InputError naming the file
    where objects.json is malformed. Length is the longer side of the footprint, as
    ``evaluation.dimensions`` measures it: the generator's airplane is 91 long and 93 wide
    (wingspan), and a measured 93 x 91 compared side by side with 91 x 93 was 2 mm off twice.
    """
    for obj in read_objects(gt_dir).values():
        if obj.name == subject and obj.size_mm is not None:
            length, width, height = obj.size_mm
            return {"length": max(length, width), "width": min(length, width), "height": height}
    return None
