"""``subscene tables``: the records → the paper's tables (tidy CSV + Markdown) and figures (PNG).

The stage reads the records (:mod:`subscene.report.records`), computes each table as a tidy
DataFrame (:mod:`subscene.report.paper_tables`), renders its Markdown in the paper's layout
(:mod:`subscene.report.layouts`) and writes both: ``reconstruction.csv`` (one row per cloud),
Tables 2–10, the tables beyond the paper, Figure 11 and the other figures, and a
``summary.md`` that gathers every Markdown table.
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from subscene.core.atomic import atomic_path
from subscene.core.options import add_options, from_args, opt, validate
from subscene.core.vocab import RECORD_VARIANTS
from subscene.report import layouts, orbits, paper_tables
from subscene.report.markdown import NA, Section
from subscene.report.records import Record, engines_of, load_record, read_id_table, records_frame

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class TablesOptions:
    """Which clouds feed the single-cloud tables and figures."""

    intrinsics_subject: str = "truck"
    """Table 10 subject (the paper: the truck in the controlled environment); another
    subject is used when it has no cloud"""
    cameras_subject: str = "truck"
    """Figure 11 subject (camera positions); another subject is used when it has no cloud"""
    camera_variants: tuple[str, ...] = opt(("controlled", "reference"), choices=RECORD_VARIANTS)
    """variants tried in order for Table 10 and Figure 11"""

    def __post_init__(self) -> None:
        validate(self, "tables")


class _Writer:
    """Writes the tables atomically and remembers what it wrote, in order, for summary.md."""

    def __init__(self, tables_dir: Path) -> None:
        self.dir = Path(tables_dir)
        self.written: list[Path] = []
        self.sections: list[Section] = []

    def csv(self, name: str, df: pd.DataFrame) -> None:
        path = self.dir / f"{name}.csv"
        with atomic_path(path) as tmp:
            df.to_csv(tmp, index=False, na_rep=NA)
        self.written.append(path)

    def copy(self, name: str, src: Path) -> None:
        """A table another stage wrote, copied byte for byte as ``name``.csv."""
        target = self.dir / f"{name}.csv"
        with atomic_path(target) as tmp:
            shutil.copyfile(src, tmp)
        self.written.append(target)

    def md(self, name: str, section: Section) -> None:
        path = self.dir / f"{name}.md"
        with atomic_path(path) as tmp:
            tmp.write_text(section.text())
        self.written.append(path)
        self.sections.append(section)

    def table(self, name: str, df: pd.DataFrame, section: Section) -> None:
        self.csv(name, df)
        self.md(name, section)


def build_tables(records: Sequence[Path], tables_dir: Path, figures_dir: Path,
                 id_tables: Sequence[Path] = (), options: TablesOptions | None = None) -> list[Path]:
    """Write reconstruction.csv, Tables 2–10 (CSV + MD), figures and summary.md; return paths."""
    from subscene.report import figures  # matplotlib import is slow; only when tables are built

    opts = options or TablesOptions()
    recs = [load_record(p) for p in records]
    frame = records_frame(recs)
    engines = engines_of(frame)
    tables_dir, figures_dir = Path(tables_dir), Path(figures_dir)
    w = _Writer(tables_dir)

    w.csv("reconstruction", paper_tables.reconstruction(frame, engines))
    t2 = paper_tables.reference_cleaning(frame, recs, engines)
    w.table("table2", t2, layouts.reference_cleaning_section(t2, engines))
    t3 = paper_tables.dimension_errors(recs, engines)
    w.table("table3", t3, layouts.dimension_errors_section(t3, engines))
    t4 = paper_tables.dimension_error_stats(t3, engines)
    w.table("table4", t4, layouts.dimension_error_stats_section(t4, engines))
    variants = paper_tables.compared_variants(frame)
    for number, engine in enumerate(engines, start=5):
        t = paper_tables.cloud_accuracy(frame, engine)
        w.table(f"table{number}_{engine}", t,
                layouts.cloud_accuracy_section(t, number, engine, variants))
    t8 = paper_tables.multi_object_accuracy(frame, engines)
    w.table("table8", t8, layouts.multi_object_accuracy_section(
        t8, show_variant=len(paper_tables.multi_object_variants(frame)) > 1))
    for src, (name, tag) in zip(id_tables, paper_tables.id_table_names(list(id_tables)), strict=True):
        ids = read_id_table(src)
        w.copy(name, src)
        w.md(name, layouts.ids_per_object_section(ids, tag))
    _intrinsics(recs, engines, opts, w)
    gt = paper_tables.gt_accuracy(frame, engines)
    w.table("gt_accuracy", gt, layouts.gt_accuracy_section(gt))
    w.csv("scale_pairs", paper_tables.scale_check(recs, engines))
    orbit_df = orbits.camera_orbits(recs)
    w.table("camera_orbits", orbit_df, layouts.camera_orbits_section(orbit_df))

    fig_paths = figures.write_figures(recs, frame, t3, figures_dir, engines,
                                      subject=opts.cameras_subject, variants=opts.camera_variants)
    w.written += fig_paths
    w.written.append(_summary(w, fig_paths, tables_dir, len(recs)))
    logger.info("wrote %d tables/figures from %d records", len(w.written), len(recs))
    return w.written


def _intrinsics(recs: Sequence[Record], engines: Sequence[str], opts: TablesOptions,
                w: _Writer) -> None:
    """Table 10: every cloud's intrinsics in the CSV, one subject's in the Markdown."""
    subject, clouds = paper_tables.intrinsics_clouds(recs, opts.intrinsics_subject,
                                                     opts.camera_variants)
    if subject is not None and subject != opts.intrinsics_subject:
        logger.warning("no intrinsics for subject %r; using %r", opts.intrinsics_subject, subject)
    what = f"the {subject} ({clouds[0]['variant']})" if clouds else "no cloud"
    w.csv("table10", paper_tables.camera_intrinsics(recs))
    w.md("table10", layouts.paper_intrinsics_section(
        paper_tables.paper_intrinsics(clouds, engines), what))


def _summary(w: _Writer, fig_paths: list[Path], tables_dir: Path, n_records: int) -> Path:
    parts = ["# subscene results\n",
             f"{n_records} point clouds. Units: millimetres for every distance, dimension and "
             "camera position (clouds scaled with the measured pairs); Np is a point count "
             "(K = thousand, M = million); O2S = reference points / cloud points. NA: the stage "
             "failed or did not apply — reconstruction.csv gives the reason.\n"]
    for s in w.sections:
        parts.append(f"## {s.title}\n\n{s.caption}\n\n{s.body}")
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
