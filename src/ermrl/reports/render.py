"""How the report writes what it computed, with one escaping rule per output format.

Everything a report shows may come from files ermrl did not just write (a run folder, its
config.json, a sweep's manifest, a grid) or from the command line: an env named
`<img src=x onerror=...>`, a variant with `|` in it, a reason with `\\input{/etc/passwd}`. So no
value reaches an output unescaped, and markup is added only by the renderers below, never
carried in a value: a table's cells are plain strings, or `Strong` for the ones the report
marks (Table 1's highest mean), and each format renders both its own way.

- HTML: `html.escape` (quotes too) for text, attributes and table cells.
- Markdown: a backslash before each character that starts markup or raw HTML (`\\`, `` ` ``, `*`,
  `_`, `<`, `|`, `~`, `&`, and a `]` before `(`, which makes a link); line breaks become spaces, so
  a table row keeps its columns. The report's own numbers need none of these, so its tables read
  as before.
- LaTeX: each of the ten special characters replaced by its escaped form; the report emits its
  own commands only (`\\textbf`, `$\\pm$`, the table's).
- CSV: a text cell that a spreadsheet would read as a formula (`=`, `+`, `-`, `@`, a tab or a
  carriage return first, and not a number) gets a leading `'`.
- File names: `stem()` keeps letters, digits, `.`, `-` and `_` and turns every other character
  into `_` (no `/`, so nothing is written outside the report folder), at most 120 characters.
- Figures: matplotlib reads `$...$` as mathematics, whose parser fails on hostile input: the
  figures' text is written with math parsing off (plots.py).
"""

from __future__ import annotations

import html
import re
from dataclasses import dataclass
from typing import Any

import pandas as pd

from ermrl.core.folder import Folder

_MD = re.compile(r"([\\`*_<|~&]|\](?=\())")
_LATEX = {"\\": r"\textbackslash{}", "{": r"\{", "}": r"\}", "$": r"\$", "&": r"\&", "#": r"\#",
          "^": r"\textasciicircum{}", "_": r"\_", "~": r"\textasciitilde{}", "%": r"\%"}
_STEM = re.compile(r"[^A-Za-z0-9._-]")


@dataclass(frozen=True)
class Strong:
    """A cell the report marks (bold in each format); `tail` follows it unmarked."""

    text: str
    tail: str = ""

    def __str__(self) -> str:
        return self.text + self.tail


def _flat(s: Any) -> str:
    return " ".join(str(s).splitlines()) if s is not None else ""


def html_text(s: Any) -> str:
    return html.escape(_flat(s), quote=True)


def md_text(s: Any) -> str:
    return _MD.sub(r"\\\1", _flat(s))


def latex_text(s: Any) -> str:
    text = "".join(_LATEX.get(c, c) for c in _flat(s))
    return text.replace("±", r"$\pm$")


def stem(s: Any, limit: int = 120) -> str:
    """A file name's stem made of safe characters only (see the module's docstring)."""
    return _STEM.sub("_", str(s))[:limit].lstrip(".") or "_"


def _cell(v: Any, text: Any, strong: tuple[str, str]) -> str:
    if isinstance(v, Strong):
        return f"{strong[0]}{text(v.text)}{strong[1]}{text(v.tail)}"
    return text(v)


def html_table(w: pd.DataFrame) -> str:
    head = "".join(f"<th>{html_text(c)}</th>" for c in ["", *w.columns])
    body = "".join("<tr><td>" + html_text(i) + "</td>"
                   + "".join(f"<td>{_cell(v, html_text, ('<b>', '</b>'))}</td>" for v in row)
                   + "</tr>" for i, row in zip(w.index, w.values))
    return f"<table><tr>{head}</tr>{body}</table>"


def markdown_table(w: pd.DataFrame) -> str:
    cols = ["", *map(md_text, w.columns)]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join([md_text(i), *(_cell(v, md_text, ("**", "**")) for v in row)])
              + " |" for i, row in zip(w.index, w.values)]
    return "\n".join(lines)


def latex_table(w: pd.DataFrame, caption: str) -> str:
    lines = [r"\begin{table}[t]", r"\centering", rf"\caption{{{latex_text(caption)}}}",
             r"\begin{tabular}{l" + "r" * len(w.columns) + "}", r"\toprule",
             " & ".join(["", *map(latex_text, w.columns)]) + r" \\", r"\midrule"]
    lines += [" & ".join([latex_text(i), *(_cell(v, latex_text, (r"\textbf{", "}"))
                                           for v in row)]) + r" \\"
              for i, row in zip(w.index, w.values)]
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def text_section(title: str, text: str) -> dict[str, str]:
    """A report section of plain text: its Markdown and HTML (the title is escaped where the
    page is put together)."""
    return dict(title=title, md=md_text(text), html=f"<p>{html_text(text)}</p>")


def table_section(title: str, w: pd.DataFrame, text: str = "") -> dict[str, str]:
    """A report section of a table, after an optional line of plain text."""
    return dict(title=title, md=(md_text(text) + "\n\n" if text else "") + markdown_table(w),
                html=(f"<p>{html_text(text)}</p>" if text else "") + html_table(w))


def csv_cell(v: Any) -> Any:
    """A text cell a spreadsheet would run as a formula, quoted; anything else as it is."""
    if isinstance(v, Strong):
        v = str(v)
    if not isinstance(v, str) or not v or v[0] not in "=+-@\t\r":
        return v
    try:
        float(v)
        return v
    except ValueError:
        return "'" + v


def write_text(out: Folder, name: str, text: str) -> None:
    out.write(name, text.encode())


def write_csv(df: pd.DataFrame, out: Folder, name: str, index: bool = True) -> None:
    """pandas writes in place, so a report killed mid-table would leave half a CSV: the text is
    made first, then written atomically; every text cell, header and index through csv_cell."""
    safe = df.map(csv_cell) if len(df) else df.copy()
    safe.columns = [csv_cell(c) for c in df.columns]
    if index:
        safe.index = df.index.map(csv_cell)
    write_text(out, name, safe.to_csv(index=index))
