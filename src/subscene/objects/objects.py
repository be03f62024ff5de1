"""``subscene objects``: which merged IDs become subscenes, and which true object each one is.

objects.csv lists every merged ID: its lifetime, whether it is reconstructed (``status`` ok)
or why not (``reason``), and, where ground truth exists, the true object it follows
(``gt_id``, ``subject``; the rule is :mod:`subscene.core.matching`'s, shared with the Gantt
chart and Table 9). Without ground truth the sample sheet's subject names the longest-lived
reconstructed ID.
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from subscene.core import matching
from subscene.core.atomic import atomic_path
from subscene.core.errors import ConfigError, InputError
from subscene.core.groundtruth import object_names, read_gt_boxes
from subscene.core.mot import (
    check_one_box_per_id_and_frame,
    labels_path,
    read_mot,
    track_classes,
)
from subscene.core.options import add_options, from_args, opt, validate

log = logging.getLogger(__name__)

OBJECT_COLUMNS = [
    "object", "track_id", "first", "last", "n_frames", "class", "status", "reason", "gt_id",
    "subject", "gt_iou", "gt_fraction",
]


@dataclass(frozen=True)
class ObjectOptions:
    """Which merged IDs are reconstructed and how they are named."""

    min_frames: int = opt(50, min=1)
    """IDs seen in fewer frames than this are listed but skipped: too few views for SfM"""
    classes: tuple[str, ...] = ()
    """reconstruct only IDs of these classes (the detector's labels, e.g. "truck,cell phone");
    empty: every class"""
    exclude: tuple[str, ...] = ("person",)
    """never reconstruct IDs of these classes: a hand holding the object is not the subject
    (give "" to exclude nothing)"""
    subject: str = ""
    """name given to the longest-lived reconstructed object when there is no ground truth"""
    gt_iou: float = opt(matching.MATCH_IOU, gt=0.0, max=1.0)
    """IoU of a track box with a gt box for that frame to count as the gt object's"""
    gt_fraction: float = opt(matching.MATCH_FRACTION, min=0.0, max=1.0)
    """an ID is a gt object when it matches it in more than this fraction of its frames"""

    def __post_init__(self) -> None:
        for name in ("classes", "exclude"):
            value = getattr(self, name)
            items = (value,) if isinstance(value, str) else tuple(value)
            object.__setattr__(self, name, tuple(str(v).strip() for v in items if str(v).strip()))
        both = set(self.classes) & set(self.exclude)
        if both:
            raise ConfigError(f"objects: {sorted(both)} both in classes (--classes) and in "
                              f"exclude (--exclude); keep each class in one list")
        validate(self, "objects")

    def class_reason(self, label: str) -> str:
        """Why an ID of class ``label`` is not reconstructed ("" when it may be)."""
        shown = repr(label) if label else "(no label)"
        if label in self.exclude:
            return f"class {shown} is excluded (objects exclude: {', '.join(self.exclude)})"
        if self.classes and label not in self.classes:
            return f"class {shown} is not one of objects classes ({', '.join(self.classes)})"
        return ""


def object_name(track_id: int) -> str:
    return f"id{int(track_id)}"


def select_objects(merged: str | Path, out: str | Path, options: ObjectOptions | None = None,
                   gt_dir: str | Path | None = None) -> pd.DataFrame:
    """Write ``objects.csv``: every merged ID, whether it is reconstructed, and why not.

    ``gt_dir`` is a ground-truth folder (gt.txt, objects.json) or its gt.txt; when given it
    must exist.
    """
    options = options or ObjectOptions()
    merged, out = Path(merged), Path(out)
    tracks = check_one_box_per_id_and_frame(read_mot(merged), merged)
    classes = track_classes(merged)
    if options.classes and not classes and len(tracks):
        raise InputError(f"{labels_path(merged)} not found: objects classes "
                         f"({', '.join(options.classes)}) need the tracks' class labels "
                         f"(written by `subscene track` and `subscene merge`)")
    names: dict[int, str] = {}
    matches = pd.DataFrame(columns=matching.MATCH_COLUMNS)
    if gt_dir is not None:
        gt = check_one_box_per_id_and_frame(read_gt_boxes(gt_dir), gt_dir)
        names = object_names(gt_dir)
        matches = matching.match_tracks(tracks, gt, options.gt_iou, options.gt_fraction)
    by_id = matches.set_index("id")
    rows = []
    for tid, g in tracks.groupby("id"):
        n = int(g["frame"].nunique())
        label = classes.get(int(tid), "")
        reason = options.class_reason(label) if classes else ""
        if not reason and n < options.min_frames:
            reason = f"only {n} frames (< min_frames {options.min_frames})"
        gid, giou, gfrac = -1, 0.0, 0.0
        if tid in by_id.index:
            m = by_id.loc[tid]
            gid, giou, gfrac = int(m["gt_id"]), float(m["mean_iou"]), float(m["fraction"])
        rows.append({
            "object": object_name(int(tid)), "track_id": int(tid),
            "first": int(g["frame"].min()), "last": int(g["frame"].max()), "n_frames": n,
            "class": label, "status": "skipped" if reason else "ok", "reason": reason,
            "gt_id": gid, "subject": names.get(gid, "") if gid > 0 else "",
            "gt_iou": round(giou, 4), "gt_fraction": round(gfrac, 4),
        })
    df = pd.DataFrame(rows, columns=OBJECT_COLUMNS)
    if not names and options.subject and (df["status"] == "ok").any():
        # Without ground truth the sample sheet's subject is the reconstructed ID seen longest:
        # of an allowed class, so a hand holding the object does not take its name.
        longest = df[df["status"] == "ok"]["n_frames"].idxmax()
        df.loc[longest, "subject"] = options.subject
    elif names:
        # Several merged IDs may overlap one true object; only the one covering it longest
        # stands for it in the evaluation, the others keep their own (empty) subject.
        named = df[(df["subject"] != "") & (df["status"] == "ok")]
        keep = named.groupby("subject")["n_frames"].idxmax()
        df.loc[~df.index.isin(keep.to_numpy()), "subject"] = ""
    if df.empty:
        log.warning("%s holds no tracks: no object to reconstruct", merged)
    for r in df[df["status"] != "ok"].itertuples():
        log.info("skipping %s: %s", r.object, r.reason)
    with atomic_path(out) as tmp:
        df.to_csv(tmp, index=False)
    return df


def read_objects(path: str | Path) -> pd.DataFrame:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"objects table not found: {path} (run `subscene objects` first)")
    return pd.read_csv(path, keep_default_na=False,
                       dtype={"object": str, "subject": str, "reason": str, "status": str,
                              "class": str})


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("merged", type=Path, help="merged tracks (MOT text)")
    p.add_argument("--out", type=Path, required=True, help="objects.csv to write")
    p.add_argument("--gt", type=Path, default=None,
                   help="ground-truth folder (gt.txt, objects.json) or its gt.txt, to name the "
                        "objects; must exist when given (default: none)")
    add_options(p, ObjectOptions)


def run_cli(args: argparse.Namespace) -> int:
    df = select_objects(args.merged, args.out, from_args(ObjectOptions, args), args.gt)
    print(df.to_string(index=False))
    return 0
