"""Markdown of the tables: the paper's number formats and one renderer for every table.

A table's layout (which rows and columns, see :mod:`subscene.report.layouts`) is a DataFrame
whose column names are the header and whose cells are already formatted; :func:`markdown_table`
turns it into a GitHub Markdown table.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import pandas as pd

from subscene.report.record import num

NA = "NA"


def fmt_np(n: Any) -> str:
    """Point counts like the paper: 812, 133.1 K, 1.04 M."""
    v = num(n)
    if v is None:
        return NA
    if abs(v) < 1e3:
        return f"{int(round(v))}"
    if abs(v) < 1e6:
        return f"{v / 1e3:.1f} K"
    return f"{v / 1e6:.2f} M"


def fmt_f(value: Any, digits: int = 2) -> str:
    v = num(value)
    return NA if v is None else f"{v:.{digits}f}"


def fmt_g(value: Any) -> str:
    """Intrinsics span 1e-4 … 1e3: four significant digits."""
    v = num(value)
    return NA if v is None else f"{v:.4g}"


def layout(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> pd.DataFrame:
    """A table's cells as a DataFrame, each value kept as it is (no dtype inference)."""
    return pd.DataFrame(list(rows), columns=list(header), dtype=object)


def markdown_table(table: pd.DataFrame, n_label_cols: int = 1) -> str:
    """A GitHub Markdown table of ``table``: its column names are the header; label columns
    left-aligned, values right-aligned; missing cells NA."""
    def cell(v: Any) -> str:
        s = NA if v is None or (isinstance(v, float) and math.isnan(v)) else str(v)
        return s.replace("|", "\\|").replace("\n", " ")

    header = list(table.columns)
    lines = ["| " + " | ".join(cell(h) for h in header) + " |",
             "|" + "|".join(":---" if i < n_label_cols else "---:" for i in range(len(header))) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |"
              for row in table.itertuples(index=False, name=None)]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Section:
    """One table's Markdown: the file ``NAME.md`` and a section of summary.md."""

    title: str
    caption: str
    body: str

    def text(self) -> str:
        return f"**{self.title}.** {self.caption}\n\n{self.body}"
