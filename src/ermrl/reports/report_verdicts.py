"""The report's sections that judge: the declared comparisons' verdicts, one table per env
(verdicts.py), and the declared pooled test (pooled_verdicts.py), each as Markdown, CSV and
LaTeX. The only sections of the report that say one row is ahead of another."""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

import pandas as pd

from ermrl.core.config import RANDOM
from ermrl.reports import pooled_verdicts, report, verdicts
from ermrl.reports.render import html_table, write_csv, write_text
from ermrl.studies.analysis import Analysis

Sections = list[dict[str, Any]]


def verdict_sections(planned: dict, sc: pd.DataFrame, evals: pd.DataFrame, out: Path,
                     plan: Analysis, against: str | None, seed: int) -> Sections:
    """The declared analysis's verdicts, one table per env (verdicts.py): the only place the
    report says that one row is ahead of another. `planned`: report.planned_seeds."""
    learners = sc[sc.algo != RANDOM]
    extra = [(v, against) for v in dict.fromkeys(learners.variant) if against and v != against]
    fam = verdicts.family(sc, evals, plan, extra, seed, planned)
    notes = " ".join(fam.notes)
    if not fam.rows.empty:
        write_csv(fam.rows, out / "verdicts.csv", index=False)
    shown = []
    for env, t in verdicts.shown(fam, report.label).items():
        stem = "verdicts_" + env.lower().replace(":", "_").replace("/", "_")
        write_text(out / f"{stem}.md", report.markdown(t) + "\n")
        title = f"Verdicts on {env}: the declared comparisons ({plan.metric})"
        write_text(out / f"{stem}.tex", report.latex(t, title))
        shown.append(dict(title=title, md=report.markdown(t), html=html_table(t)))
    head = dict(title="The declared analysis", md=notes,
                html=f"<p>{html.escape(notes)}</p>")
    return [head, *shown]


def pooled_sections(planned: dict, sc: pd.DataFrame, evals: pd.DataFrame, out: Path,
                    plan: Analysis, seed: int, subset: bool = False) -> Sections:
    """The declared pooled test ([analysis.pooled]; pooled_verdicts.py), or why it is not
    computed yet: as Markdown, CSV and LaTeX."""
    t = pooled_verdicts.pooled_family(sc, evals, plan, planned, seed, subset)
    notes = " ".join(t.notes)
    title = "The pooled test (declared)"
    if t.rows.empty:
        return [dict(title=title, md=notes, html=f"<p>{html.escape(notes)}</p>")]
    write_csv(t.rows, out / "pooled.csv", index=False)
    w = pooled_verdicts.shown(t)
    write_text(out / "pooled.md", report.markdown(w) + "\n\n" + notes + "\n")
    write_text(out / "pooled.tex", report.latex(w, title))
    return [dict(title=title, md=report.markdown(w) + "\n\n" + notes,
                 html=html_table(w.map(lambda v: html.escape(str(v))))
                 + f"<p>{html.escape(notes)}</p>")]
