"""Tracking metrics against ground truth: IDF1, MOTA, MOTP, ID switches, ... with py-motmetrics,
and HOTA (DetA, AssA, LocA, ...) as TrackEval defines it (:mod:`subscene.tracking.hota`).

Files are read with ``motmetrics.io.loadtxt(path, fmt="mot15-2D")``, unchanged (gt rows with
flag 0 are ignored, as MOTChallenge does, through ``min_confidence=1``). A track box matches
a gt box when their IoU is at least ``iou`` (motmetrics distance ``1 - IoU <= 1 - iou``).

motmetrics 1.4's ``utils.compare_to_groundtruth`` calls ``np.asfarray``, which numpy 2
removed; ``accumulate`` below is the same per-frame loop with the project's one box IoU
(:func:`subscene.core.geometry.pairwise_iou`, the same formula as motmetrics' ``boxiou``) so
no numpy function has to be patched back. All metric definitions are motmetrics'.

Output: a tidy CSV ``name,metric,value`` (one row per tracks file and metric) and a Markdown
table beside it (``.md``, one row per tracks file). ``motp`` is motmetrics' mean matched
distance ``1 - IoU`` (lower is better); ``motp_iou = 1 - motp`` is the MOTChallenge-style
overlap. ``num_ids`` counts the distinct track IDs in the file. HOTA needs no IoU threshold
(it averages over 19); ``hota``, ``deta``, ``assa``, ``loca``, ``detre``, ``detpr``, ``assre``,
``asspr`` are its means over them.
"""

from __future__ import annotations

import argparse
import logging
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from subscene.core.atomic import atomic_path
from subscene.core.errors import ConfigError, InputError
from subscene.core.geometry import pairwise_iou
from subscene.core.groundtruth import gt_files
from subscene.core.mot import check_one_box_per_id_and_frame, read_mot
from subscene.core.options import add_options, from_args, opt, validate
from subscene.tracking.hota import HOTA_FIELDS, hota

logger = logging.getLogger(__name__)

MOT_METRICS = ["idf1", "idp", "idr", "recall", "precision", "num_unique_objects",
               "mostly_tracked", "partially_tracked", "mostly_lost", "num_false_positives",
               "num_misses", "num_switches", "num_fragmentations", "mota", "motp",
               "num_transfer", "num_ascend", "num_migrate", "num_objects", "num_predictions"]
# Markdown column -> metric, in the order MOTChallenge papers print them.
MARKDOWN_COLUMNS = {"IDs": "num_ids", "HOTA": "hota", "DetA": "deta", "AssA": "assa",
                    "IDF1": "idf1", "IDP": "idp", "IDR": "idr",
                    "MOTA": "mota", "MOTP (IoU)": "motp_iou", "ID sw.": "num_switches",
                    "Frag.": "num_fragmentations", "MT": "mostly_tracked",
                    "PT": "partially_tracked", "ML": "mostly_lost", "FP": "num_false_positives",
                    "FN": "num_misses", "Recall": "recall", "Precision": "precision"}
RATIOS = {"idf1", "idp", "idr", "recall", "precision", "mota", "motp", "motp_iou", *HOTA_FIELDS}


@dataclass(frozen=True)
class MetricsOptions:
    """How track boxes are matched to gt boxes."""

    iou: float = opt(0.5, gt=0.0, max=1.0)
    """minimum IoU between a track box and a gt box to count as a match"""

    def __post_init__(self) -> None:
        validate(self, "metrics")


@dataclass(frozen=True)
class MetricsResult:
    csv: Path
    markdown: Path
    table: pd.DataFrame


def _load(path: Path, gt: bool) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(motmetrics' frame, ours) of one file; gt rows with flag 0 are left out of both."""
    import motmetrics as mm

    if not path.is_file():
        raise InputError(f"{'ground truth' if gt else 'tracks'} file not found: {path}")
    # Our reader first: it names the line of a malformed or non-finite value, and a repeated
    # (frame, id) pair would be scored twice by motmetrics (IDF1 shifts) instead of refused.
    ours = check_one_box_per_id_and_frame(read_mot(path), path)
    if gt:
        ours = ours.loc[ours["conf"] != 0].reset_index(drop=True)  # MOTChallenge flag 0: ignore
    try:
        with warnings.catch_warnings():
            # motmetrics 1.4 subtracts a tuple from two columns; pandas 3 only warns about it
            warnings.simplefilter("ignore")
            return mm.io.loadtxt(str(path), fmt="mot15-2D", min_confidence=1 if gt else -1), ours
    except (ValueError, TypeError, pd.errors.ParserError) as exc:
        raise InputError(
            f"{path}: not readable as MOTChallenge text "
            f"(frame,id,left,top,width,height,...): {exc}"
        ) from exc


def accumulate(gt: pd.DataFrame, tracks: pd.DataFrame, iou: float = 0.5):
    """A ``motmetrics.MOTAccumulator`` of ``tracks`` vs ``gt`` (frames of either file)."""
    import motmetrics as mm

    acc = mm.MOTAccumulator(auto_id=False)
    fields = ["X", "Y", "Width", "Height"]
    by_gt = {f: g for f, g in gt[fields].groupby(level="FrameId")}
    by_tr = {f: g for f, g in tracks[fields].groupby(level="FrameId")}
    for fid in sorted(set(by_gt) | set(by_tr)):
        g, t = by_gt.get(fid), by_tr.get(fid)
        oids = g.index.get_level_values("Id").to_numpy() if g is not None else np.empty(0)
        hids = t.index.get_level_values("Id").to_numpy() if t is not None else np.empty(0)
        if len(oids) and len(hids):
            a = g.to_numpy(dtype=float)
            b = t.to_numpy(dtype=float)
            dist = 1.0 - pairwise_iou(a, b)
            dist = np.where(dist > 1.0 - iou, np.nan, dist)
        else:
            dist = np.empty((len(oids), len(hids)))
        acc.update(oids, hids, dist, frameid=int(fid))
    return acc


def compute_metrics(gt: str | Path, tracks: str | Path, options: MetricsOptions | None = None
                    ) -> dict[str, float]:
    """All ``MOT_METRICS`` (plus ``num_ids``, ``motp_iou``) and HOTA's of one tracks file.

    ``gt`` is a MOTChallenge gt.txt or the gt folder holding it.
    """
    import motmetrics as mm

    options = options or MetricsOptions()
    (gt_df, gt_boxes), (tr_df, tr_boxes) = _load(gt_files(gt)[0], True), _load(Path(tracks), False)
    if gt_df.empty:
        raise InputError(f"{gt}: ground truth has no rows (with flag 1); nothing to score against")
    acc = accumulate(gt_df, tr_df, options.iou)
    summary = mm.metrics.create().compute(acc, metrics=MOT_METRICS, name="x")
    values = {m: float(summary.loc["x", m]) for m in MOT_METRICS}
    values["motp_iou"] = 1.0 - values["motp"] if np.isfinite(values["motp"]) else float("nan")
    values["num_ids"] = float(tr_df.index.get_level_values("Id").nunique())
    values.update(hota(gt_boxes, tr_boxes))
    return values


def metrics_markdown(tidy: pd.DataFrame) -> str:
    wide = tidy.pivot(index="name", columns="metric", values="value")
    wide = wide.reindex(tidy["name"].drop_duplicates())
    lines = ["| Tracks | " + " | ".join(MARKDOWN_COLUMNS) + " |",
             "|---|" + "---|" * len(MARKDOWN_COLUMNS)]
    for name, row in wide.iterrows():
        cells = []
        for metric in MARKDOWN_COLUMNS.values():
            v = row.get(metric, np.nan)
            if not np.isfinite(v):
                cells.append("–")
            elif metric in RATIOS:
                cells.append(f"{100 * v:.1f}")
            else:
                cells.append(f"{int(v)}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\nRatios in %; MOTP as mean IoU of matched boxes.\n"


def tracking_metrics(gt: str | Path, tracks: dict[str, str | Path], out: str | Path,
                     options: MetricsOptions | None = None) -> MetricsResult:
    """Score each named tracks file against ``gt``; write tidy CSV ``out`` and ``out``.md."""
    options = options or MetricsOptions()
    if not tracks:
        raise ConfigError("metrics: give at least one --tracks NAME=FILE")
    out = Path(out)
    rows = []
    for name, path in tracks.items():
        values = compute_metrics(gt, path, options)
        rows += [{"name": name, "metric": m, "value": v} for m, v in values.items()]
        logger.info("%s: HOTA %.3f, IDF1 %.3f, MOTA %.3f, %d IDs, %d switches", name,
                    values["hota"], values["idf1"], values["mota"], values["num_ids"],
                    values["num_switches"])
    tidy = pd.DataFrame(rows, columns=["name", "metric", "value"])
    md = out.with_suffix(".md")
    with atomic_path(out) as tmp:
        tidy.to_csv(tmp, index=False, float_format="%.6g")
    with atomic_path(md) as tmp:
        tmp.write_text(metrics_markdown(tidy))
    return MetricsResult(out, md, tidy)


def parse_named(items: list[str]) -> dict[str, Path]:
    """``["before=a.txt", "b.txt"]`` -> ``{"before": a.txt, "b": b.txt}``."""
    named: dict[str, Path] = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep:
            name, path = Path(item).stem, item
        name, path = name.strip(), path.strip()
        if not name or not path:
            raise ConfigError(f"--tracks {item!r}: expected NAME=FILE, e.g. before=tracks.txt")
        if name in named:
            raise ConfigError(f"--tracks: name {name!r} given twice; name each file uniquely")
        named[name] = Path(path)
    return named


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--gt", type=Path, required=True,
                   help="ground truth: MOTChallenge gt.txt or the gt folder holding it")
    p.add_argument("--tracks", action="append", required=True, metavar="NAME=FILE",
                   help="tracks to score (MOT text), repeatable: --tracks before=tracks.txt "
                        "--tracks after=merged.txt")
    p.add_argument("--out", type=Path, required=True,
                   help="tidy CSV name,metric,value (Markdown written beside it)")
    add_options(p, MetricsOptions)


def run_cli(args: argparse.Namespace) -> int:
    res = tracking_metrics(args.gt, parse_named(args.tracks), args.out,
                           from_args(MetricsOptions, args))
    print(res.markdown.read_text(), end="")
    return 0
