"""Check (or rewrite) the tables of a docs section against the report they were copied from.

A results section in docs/ (ablation.md's "## Results: HalfCheetah-v5", ...) shows the Markdown
tables of one `ermrl report` as written. This compares them, table by table in order, with the
report's report.md and says which differ; `--write` puts the report's tables in their place.

    ermrl report benchmarks/results/ablation-sac-100k --against erm --no-paper --out /tmp/r
    python benchmarks/doc_tables.py docs/ablation.md "## Results: HalfCheetah-v5" /tmp/r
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


def section(lines: list[str], header: str) -> tuple[int, int]:
    if header not in lines:
        sys.exit(f"doc_tables: no line '{header}' in the doc; give the section's header line")
    start = lines.index(header)
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    return start, end


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("doc", type=Path)
    p.add_argument("header", help="the section's header line, e.g. '## Results: Hopper-v5'")
    p.add_argument("report", type=Path, help="the folder `ermrl report --out` wrote")
    p.add_argument("--write", action="store_true", help="replace the section's tables")
    a = p.parse_args()
    doc = a.doc.read_text().split("\n")
    rep = (a.report / "report.md").read_text().split("\n")
    lo, hi = section(doc, a.header)
    mine = [(i, j) for i, j in tables(doc) if lo < i < hi]
    first = next(i for i, line in enumerate(rep) if line.startswith("## Table 1"))
    theirs = [rep[i:j] for i, j in tables(rep) if i > first]  # not the list of unfinished runs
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
