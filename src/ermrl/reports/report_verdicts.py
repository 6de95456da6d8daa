"""The report's sections that judge: the declared comparisons' verdicts, one table per env
(verdicts.py), and the declared pooled test (pooled_verdicts.py), each as Markdown, CSV and
LaTeX. The only sections of the report that say one row is ahead of another."""

from __future__ import annotations

from typing import Any

import pandas as pd

from ermrl.core.config import RANDOM
from ermrl.core.folder import Folder
from ermrl.reports import pooled_verdicts, render, report, verdicts
from ermrl.studies.analysis import Analysis

Sections = list[dict[str, Any]]


def verdict_sections(planned: dict, sc: pd.DataFrame, evals: pd.DataFrame, out: Folder,
                     plan: Analysis, against: str | None, seed: int) -> Sections:
    """The declared analysis's verdicts, one table per env (verdicts.py): the only place the
    report says that one row is ahead of another. `planned`: report.planned_seeds."""
    learners = sc[sc.algo != RANDOM]
    extra = [(v, against) for v in dict.fromkeys(learners.variant) if against and v != against]
    fam = verdicts.family(sc, evals, plan, extra, seed, planned)
    notes = " ".join(fam.notes)
    if not fam.rows.empty:
        render.write_csv(fam.rows, out, "verdicts.csv", index=False)
    shown = []
    for env, t in verdicts.shown(fam, report.label).items():
        name = render.stem("verdicts_" + env.lower())
        render.write_text(out, f"{name}.md", render.markdown_table(t) + "\n")
        title = f"Verdicts on {env}: the declared comparisons ({plan.metric})"
        render.write_text(out, f"{name}.tex", render.latex_table(t, title))
        shown.append(render.table_section(title, t))
    head = render.text_section("The declared analysis", notes)
    return [head, *shown]


def pooled_sections(planned: dict, sc: pd.DataFrame, evals: pd.DataFrame, out: Folder,
                    plan: Analysis, seed: int, subset: bool = False,
                    manifest: bool = True) -> Sections:
    """The declared pooled test ([analysis.pooled]; pooled_verdicts.py), or why it is not
    computed yet: as Markdown, CSV and LaTeX."""
    t = pooled_verdicts.pooled_family(sc, evals, plan, planned, seed, subset, manifest)
    notes = " ".join(t.notes)
    title = "The pooled test (declared)"
    if t.rows.empty:
        return [render.text_section(title, notes)]
    render.write_csv(t.rows, out, "pooled.csv", index=False)
    w = pooled_verdicts.shown(t)
    body = render.markdown_table(w) + "\n\n" + render.md_text(notes)
    render.write_text(out, "pooled.md", body + "\n")
    render.write_text(out, "pooled.tex", render.latex_table(w, title))
    section = render.table_section(title, w)
    return [dict(title=title, md=section["md"] + "\n\n" + render.md_text(notes),
                 html=section["html"] + f"<p>{render.html_text(notes)}</p>")]
