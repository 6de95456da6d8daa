"""How the report writes what it computed: an HTML table, a file written atomically, a CSV.
Shared by report_html.py and report_verdicts.py, so both write the same way."""

from __future__ import annotations

import html
from pathlib import Path

import pandas as pd

from ermrl.core.atomic import write_bytes_atomic


def html_table(w: pd.DataFrame) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in ["", *w.columns])
    body = "".join("<tr><td>" + html.escape(str(i)) + "</td>"
                   + "".join(f"<td>{v}</td>" for v in row) + "</tr>"
                   for i, row in zip(w.index, w.values))
    return f"<table><tr>{head}</tr>{body}</table>"


def write_text(path: Path, text: str) -> None:
    write_bytes_atomic(path, text.encode())


def write_csv(df: pd.DataFrame, path: Path, index: bool = True) -> None:
    """pandas writes in place; a report killed mid-table would leave half a CSV."""
    write_text(path, df.to_csv(index=index))
