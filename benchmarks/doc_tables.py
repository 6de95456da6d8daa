"""Check (or rewrite) the tables of a docs section against the report they were copied from.

A results section in docs/ (ablation.md's "## Results: HalfCheetah-v5", ...) shows the Markdown
tables of one `ermrl report` as written. This compares them, table by table in order, with the
report's report.md and says which differ; `--write` puts the report's tables in their place.

    ermrl report benchmarks/results/ablation-sac-100k --against erm --no-paper --out /tmp/r
    python benchmarks/doc_tables.py docs/ablation.md "## Results: HalfCheetah-v5" /tmp/r

A section runs from its header line to the next heading of any level, so a `###` subsection
can show another report's tables (ablation.md's Hopper section holds the five-seed report and,
below it, the fifteen-seed one). `--only PREFIX` (repeatable) keeps the report's tables whose
`## ` heading starts with PREFIX, for a section that shows a few of a report's tables:

    python benchmarks/doc_tables.py docs/ablation.md "### Seeds 25-70 only" /tmp/r2 --only Verdicts
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def tables(lines: list[str]) -> list[tuple[int, int]]:
    """(first, end) line indices of each Markdown table."""
    out, i = [], 0
    while i < len(lines):
        if lines[i].startswith("|"):
            j = i
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            out.append((i, j))
            i = j
        else:
            i += 1
    return out


def headings(lines: list[str]) -> list[int]:
    """Indices of the Markdown heading lines, leaving out fenced code (a `# comment` in bash)."""
    out, fenced = [], False
    for i, line in enumerate(lines):
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and line.startswith("#"):
            out.append(i)
    return out


def section(lines: list[str], header: str) -> tuple[int, int]:
    if header not in lines:
        sys.exit(f"doc_tables: no line '{header}' in the doc; give the section's header line")
    start = lines.index(header)
    end = next((i for i in headings(lines) if i > start), len(lines))
    return start, end


def report_tables(rep: list[str], only: list[str]) -> list[list[str]]:
    """The report's tables after its run list, each kept where `only` is empty or its `## `
    heading starts with one of `only`."""
    first = next(i for i, line in enumerate(rep) if line.startswith("## Table 1"))
    heads = [i for i in headings(rep) if rep[i].startswith("## ")]
    out = []
    for i, j in tables(rep):
        if i <= first:  # not the list of unfinished runs
            continue
        title = rep[max(h for h in heads if h < i)][3:]
        if not only or any(title.startswith(p) for p in only):
            out.append(rep[i:j])
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("doc", type=Path)
    p.add_argument("header", help="the section's header line, e.g. '## Results: Hopper-v5'")
    p.add_argument("report", type=Path, help="the folder `ermrl report --out` wrote")
    p.add_argument("--only", action="append", default=[], metavar="PREFIX",
                   help="keep the report's tables under a '## ' heading starting with PREFIX")
    p.add_argument("--write", action="store_true", help="replace the section's tables")
    a = p.parse_args()
    doc = a.doc.read_text().split("\n")
    rep = (a.report / "report.md").read_text().split("\n")
    lo, hi = section(doc, a.header)
    mine = [(i, j) for i, j in tables(doc) if lo < i < hi]
    theirs = report_tables(rep, a.only)
    if len(mine) != len(theirs):
        print(f"the section has {len(mine)} tables, the report {len(theirs)}")
        return 1
    differ = [k for k, ((i, j), t) in enumerate(zip(mine, theirs)) if doc[i:j] != t]
    if a.write:
        for (i, j), t in reversed(list(zip(mine, theirs))):
            doc[i:j] = t
        a.doc.write_text("\n".join(doc))
    verb = "rewritten" if a.write else "differ"
    print(f"{len(mine)} tables; {verb}: {', '.join(str(k + 1) for k in differ) or 'none'}")
    return 0 if a.write or not differ else 1


if __name__ == "__main__":
    sys.exit(main())
