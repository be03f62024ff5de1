"""MOTChallenge text files: the contract between detect, track, merge and evaluation.

Rows are ``frame,id,left,top,width,height,conf,x,y,z`` with 1-based frames; detections
carry ``id = -1``. Ground truth from the generator uses the MOTChallenge gt layout
``frame,id,left,top,width,height,flag,class,visibility``. py-motmetrics
(``motmetrics.io.loadtxt(path, fmt="mot15-2D")``) reads both unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from subscene.core.atomic import atomic_path
from subscene.core.errors import InputError

MOT_COLUMNS = ["frame", "id", "left", "top", "width", "height", "conf", "x", "y", "z"]
GT_COLUMNS = ["frame", "id", "left", "top", "width", "height", "flag", "class", "visibility"]


@dataclass(frozen=True)
class Box:
    left: float
    top: float
    width: float
    height: float

    @property
    def xyxy(self) -> tuple[float, float, float, float]:
        return (self.left, self.top, self.left + self.width, self.top + self.height)


def empty_tracks() -> pd.DataFrame:
    return pd.DataFrame({c: pd.Series(dtype="int64" if c in ("frame", "id") else "float64")
                         for c in MOT_COLUMNS})


def read_mot(path: str | Path) -> pd.DataFrame:
    """Read a MOT file (detections, tracks or gt) into a frame with at least MOT_COLUMNS[:7].

    An empty file is a valid file with no rows. Malformed lines raise InputError naming the
    file and line.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"MOT file not found: {path}")
    rows: list[list[float]] = []
    with path.open() as fh:
        for lineno, line in enumerate(fh, start=1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            parts = line.replace(" ", "").split(",")
            if len(parts) < 6:
                raise InputError(
                    f"{path}:{lineno}: expected at least 6 comma-separated values "
                    f"(frame,id,left,top,width,height[,conf,x,y,z]), got {len(parts)}"
                )
            try:
                vals = [float(p) for p in parts[:10]]
            except ValueError as exc:
                raise InputError(f"{path}:{lineno}: not a number in {line!r}") from exc
            vals += [-1.0] * (10 - len(vals))
            if len(parts) < 7:
                vals[6] = 1.0
            bad = [name for name, v in zip(MOT_COLUMNS[:7], vals, strict=False)
                   if not math.isfinite(v)]
            if bad:
                raise InputError(f"{path}:{lineno}: {', '.join(bad)} not a finite number in "
                                 f"{line!r}; fix or drop that row")
            if vals[0] < 1 or vals[0] != int(vals[0]):
                raise InputError(f"{path}:{lineno}: frame must be a 1-based integer, got {parts[0]}")
            if vals[4] < 0 or vals[5] < 0:
                raise InputError(f"{path}:{lineno}: negative box width/height")
            rows.append(vals)
    if not rows:
        return empty_tracks()
    arr = np.asarray(rows, dtype=float)
    df = pd.DataFrame(arr, columns=MOT_COLUMNS)
    df["frame"] = df["frame"].astype("int64")
    df["id"] = df["id"].astype("int64")
    return df.sort_values(["frame", "id"], kind="stable").reset_index(drop=True)


def check_one_box_per_id_and_frame(df: pd.DataFrame, source: str | Path) -> pd.DataFrame:
    """InputError when an ID (>= 0) has two boxes in one frame; ``df`` unchanged otherwise.

    Tracks and ground truth have one box per ID and frame; a repeated (frame, id) pair (a file
    concatenated twice, two trackers' outputs in one file) would count twice in IDF1 and in
    the frames an object is seen, so objects, gantt and metrics reject it instead.
    """
    tracked = df.loc[df["id"] >= 0, ["frame", "id"]]
    dup = tracked.duplicated(keep="first")
    if dup.any():
        first = tracked.loc[dup].iloc[0]
        n = int(dup.sum())
        raise InputError(
            f"{source}: id {int(first['id'])} has more than one box in frame "
            f"{int(first['frame'])}" + (f" ({n} repeated (frame, id) rows in all)" if n > 1 else "")
            + "; tracks and ground truth need one box per ID and frame (was the file written "
            "twice, or two files joined?)")
    return df


def read_track_labels(mot_path: str | Path) -> pd.DataFrame | None:
    """The ``id,label,n_frames`` sidecar of a tracks file (None where there is none)."""
    side = labels_path(mot_path)
    if not side.is_file():
        return None
    try:
        labels = pd.read_csv(side, keep_default_na=False, dtype={"label": str})
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise InputError(f"{side}: unreadable labels table ({exc}); fix or delete it") from exc
    if not {"id", "label"} <= set(labels.columns):
        raise InputError(f"{side}: labels table needs columns id,label; has {list(labels.columns)}")
    try:
        labels["id"] = labels["id"].astype("int64")
    except (TypeError, ValueError) as exc:
        raise InputError(f"{side}: column id must hold integer track IDs ({exc})") from exc
    return labels


def track_classes(mot_path: str | Path) -> dict[int, str]:
    """Track ID -> class label from the tracks' sidecar; {} where there is none."""
    labels = read_track_labels(mot_path)
    if labels is None:
        return {}
    return dict(zip(labels["id"].astype(int), labels["label"].astype(str), strict=True))


def format_mot(df: pd.DataFrame) -> str:
    lines = []
    for r in df.itertuples(index=False):
        conf = getattr(r, "conf", 1.0)
        x, y, z = (getattr(r, c, -1.0) for c in ("x", "y", "z"))
        lines.append(
            f"{int(r.frame)},{int(r.id)},{r.left:.2f},{r.top:.2f},{r.width:.2f},{r.height:.2f},"
            f"{conf:.4f},{x:g},{y:g},{z:g}"
        )
    return "\n".join(lines) + ("\n" if lines else "")


def write_mot(df: pd.DataFrame, path: str | Path) -> Path:
    """Write rows sorted by frame then id, atomically."""
    path = Path(path)
    df = df.sort_values(["frame", "id"], kind="stable")
    with atomic_path(path) as tmp:
        tmp.write_text(format_mot(df))
    return path


def read_gt(path: str | Path) -> pd.DataFrame:
    """Read a MOTChallenge gt file (flag/class/visibility columns)."""
    df = read_mot(path)
    return df.rename(columns={"conf": "flag", "x": "class", "y": "visibility"}).drop(columns="z")


def write_gt(df: pd.DataFrame, path: str | Path) -> Path:
    path = Path(path)
    df = df.sort_values(["frame", "id"], kind="stable")
    cols = df[["frame", "id", "left", "top", "width", "height", "flag", "class", "visibility"]]
    lines = [
        f"{int(f)},{int(i)},{x:.2f},{y:.2f},{w:.2f},{h:.2f},{int(fl)},{int(c)},{v:.4f}"
        for f, i, x, y, w, h, fl, c, v in cols.to_numpy(dtype=float)
    ]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + ("\n" if lines else ""))
    return path


def labels_path(mot_path: str | Path) -> Path:
    """Sidecar table beside a MOT file: ``detections.txt`` -> ``detections.labels.csv``."""
    p = Path(mot_path)
    return p.with_name(p.stem + ".labels.csv")
