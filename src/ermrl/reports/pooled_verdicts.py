"""The declared pooled analysis (`[analysis.pooled]`, analysis.py) applied to a folder's runs:
the primary pooled test of one pair over every cell (reports/pooled.py), its secondary families
(one pooled test per algorithm, Holm over them; one per env, Holm over them), the secondary test
without the cells the plan names, and van Elteren's rank-sum test beside the primary.

There is one look: nothing is computed until every planned run of every cell is finished on
both arms. Until then the report says how many are, and no p, estimate or verdict is written, so
an interim table cannot be read as a result. No JAX.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ermrl.core.config import RANDOM
from ermrl.reports import pooled
from ermrl.reports.significance import holm
from ermrl.reports.verdicts import Planned, metric_scores
from ermrl.studies.analysis import Analysis

NOT = "not distinguishable"


@dataclass(frozen=True)
class PooledTable:
    rows: pd.DataFrame  # empty until every planned run is done
    notes: list[str]


def _cells(sc: pd.DataFrame, planned: Planned, pair: tuple[str, str]) -> list[tuple[str, str]]:
    """The (algo, env) cells the plan gives both arms of the pair (else: those with runs)."""
    have = set(planned) or set(zip(sc.algo, sc.env, sc.variant))
    x, y = pair
    return sorted({(a, e) for a, e, v in have if a != RANDOM and (a, e, x) in have
                   and (a, e, y) in have})


def words(x: str, y: str, p: float, alpha: float, estimate: float) -> str:
    """The verdict in the words the plan fixed (docs/replication.md, Table 1 at 1M)."""
    if not p < alpha:
        return NOT
    side = "ahead of" if estimate > 0 else "behind"
    return (f"{x} {side} {y} on average over the cells (the mean standardised difference is "
            f"{'above' if estimate > 0 else 'below'} 0; not a claim about any one cell)")


Values = dict[tuple[str, str, str], dict[int, float]]  # (algo, env, variant) -> seed -> metric


def pooled_family(sc: pd.DataFrame, evals: pd.DataFrame, analysis: Analysis, planned: Planned,
                  seed: int = 0, subset: bool = False, manifest: bool = True) -> PooledTable:
    """The pooled table, or why it is not computed: a run of its cells not finished, `subset`
    (the report's --seeds), as the plan's one test uses every planned seed, or no `manifest`
    (sweep.json), without which the planned runs are unknown and the finished ones would stand
    for them."""
    spec = analysis.pooled
    assert spec is not None
    x, y = spec.compare
    cells = _cells(sc, planned, spec.compare)
    learners = sc[sc.algo != RANDOM]
    value = learners.name.map(metric_scores(learners, evals, analysis.metric))
    got: Values = {(a, e, v): dict(zip(g.seed.astype(int), value[g.index].astype(float)))
                   for (a, e, v), g in learners.groupby(["algo", "env", "variant"])}
    want = {(a, e, v): planned.get((a, e, v)) or tuple(got.get((a, e, v), {}))
            for a, e in cells for v in (x, y)}
    head = (f"Pooled test of {x} > {y} (declared; {analysis.describe_metric()}): over "
            f"{len(cells)} cells, each cell's difference of means divided by the standard "
            "deviation of all its runs, averaged with equal weights; a stratified permutation "
            "test (labels exchanged within a cell only), two-sided, alpha "
            f"{spec.alpha:g}.")
    if not manifest:
        return PooledTable(pd.DataFrame(), [head, (
            "Not computed: the folder has no sweep manifest (sweep.json), so the runs the plan "
            "asked for are unknown; the declared test is taken only over a sweep's planned runs.")])
    if (why := _waiting(cells, got, want, subset)) is not None:
        return PooledTable(pd.DataFrame(), [head, why])
    rows, primary = _judged(cells, got, want, analysis, seed)
    return PooledTable(pd.DataFrame(rows), [head, *_checks(primary, spec.alpha),
                                            *CAVEATS])


CAVEATS = [
    "The null is that within each cell the runs of both arms are exchangeable (one "
    "distribution); a rejection says the arms differ in at least one cell, and the estimate's "
    "sign gives the direction of the cells' equal-weight average standardised difference. It "
    "says nothing of any one cell.",
    "Secondary tests (gatekeeping, the plan's addendum of 2026-12-23): they are read only where "
    "the primary test rejects; otherwise their rows say 'not read'. Each secondary family is "
    "Holm-corrected within itself.",
    f"The interval is a stratified-bootstrap percentile interval ({pooled.BOOT} resamples); at "
    "five seeds a side it runs narrow (about 89% coverage under no effect, simulated), so the "
    "permutation p decides where the two disagree."]


def _checks(primary: pooled.Result, alpha: float) -> list[str]:
    """The declared sensitivity checks beside the primary: van Elteren's ranks and the paired
    sign flips; each changes no verdict, and where one disagrees with the primary it says so."""
    rejects = primary.p < alpha
    rank_agrees = (primary.p_rank < alpha) == rejects and (
        not rejects or (primary.z_rank > 0) == (primary.estimate > 0))
    out = [f"Van Elteren's stratified rank-sum test over the same cells (declared sensitivity "
           f"check, ranks only): z = {primary.z_rank:.2f}, p = {primary.p_rank:.4f}" + (
               "." if rank_agrees else f"; it does not agree with the primary test at alpha "
               f"{alpha:g}, so the primary's verdict depends on the size of the differences, "
               "not only on their order (the primary's verdict stands).")]
    if primary.p_paired is None:
        out.append("The paired sign-flip check is not computed: the arms' seeds do not pair.")
    else:
        agrees = (primary.p_paired < alpha) == rejects
        out.append(f"Paired sign-flip test over the seed pairs (declared sensitivity check: the "
                   f"two arms of a seed share their initial networks and env seeds): p = "
                   f"{primary.p_paired:.4f}" + ("." if agrees else
                                                 f"; it does not agree with the primary test at "
                                                 f"alpha {alpha:g} (the primary's verdict "
                                                 "stands)."))
    return out


def _waiting(cells: list, got: Values, want: dict, subset: bool) -> str | None:
    """Why the one look cannot be taken yet, or None."""
    n_want = sum(len(s) for s in want.values())
    n_done = sum(sum(s in got.get(k, {}) for s in seeds) for k, seeds in want.items())
    if not cells:
        return "No cell has both arms planned."
    if subset:
        return ("Not computed: --seeds selects some of the folder's seeds, and the declared test "
                "is taken once, over every planned seed.")
    if n_done < n_want or n_want == 0:
        return (f"Not computed yet: the plan takes one look, once every planned run of its cells "
                f"has finished ({n_done} of {n_want} are). Until then no pooled p, estimate or "
                "verdict exists, and the per-cell tables are interim and descriptive.")
    return None


def _judged(cells: list[tuple[str, str]], got: Values, want: dict, analysis: Analysis,
            seed: int) -> tuple[list[dict], pooled.Result]:
    """The primary row, each secondary family's rows (Holm within the family) and the test
    without the cells the plan names; and the primary's result."""
    spec = analysis.pooled
    assert spec is not None
    x, y = spec.compare

    def data(group: list[tuple[str, str]]) -> list[pooled.Cell]:
        def arm(a: str, e: str, v: str) -> np.ndarray:
            return np.array([got[(a, e, v)][s] for s in want[(a, e, v)]])
        return [(arm(a, e, x), arm(a, e, y)) for a, e in group]

    paired = all(want[(a, e, x)] == want[(a, e, y)] for a, e in cells)  # seed by seed
    primary = pooled.test(data(cells), seed=seed, paired=paired)

    def row(name: str, family: str, group: list, res: pooled.Result,
            p_holm: float | None = None) -> dict:
        adj = res.p if p_holm is None else p_holm
        read = family == "primary" or primary.p < spec.alpha  # gatekeeping
        return dict(analysis=name, family=family, cells=len(group), estimate=res.estimate,
                    ci_low=res.ci_low, ci_high=res.ci_high, p=res.p, p_holm=adj,
                    alpha=spec.alpha, exact=res.exact,
                    verdict=words(x, y, adj, spec.alpha, res.estimate) if read else
                    "not read: the primary test is not distinguishable")

    rows = [row("all cells", "primary", cells, primary)]
    for key in spec.by:
        groups: dict[str, list[tuple[str, str]]] = {}
        for a, e in cells:
            groups.setdefault(a if key == "algo" else e, []).append((a, e))
        names = sorted(groups)
        res = [pooled.test(data(groups[n]), seed=seed) for n in names]
        rows += [row(n.upper() if key == "algo" else n, f"by {key} (Holm over {len(names)})",
                     groups[n], r, float(adj))
                 for n, r, adj in zip(names, res, holm(np.array([r.p for r in res])))]
    if rest := [c for c in cells if c not in spec.without] if spec.without else []:
        left = ", ".join(f"{a.upper()} on {e}" for a, e in spec.without)
        rows.append(row(f"without {left}", "secondary", rest, pooled.test(data(rest), seed=seed)))
    return rows, primary


def shown(t: PooledTable) -> pd.DataFrame:
    """The table as the report prints it."""
    if t.rows.empty:
        return pd.DataFrame()
    out = pd.DataFrame({
        "family": t.rows.family, "cells": t.rows.cells.astype(str),
        "estimate [95% CI]": [f"{r.estimate:.3f} [{r.ci_low:.3f}, {r.ci_high:.3f}]"
                              for r in t.rows.itertuples()],
        "p (permutation)": [f"{p:.4f}" for p in t.rows.p],
        "p (Holm)": ["–" if f in ("primary", "secondary") else f"{p:.4f}"
                     for f, p in zip(t.rows.family, t.rows.p_holm)],
        "alpha": [f"{a:g}" for a in t.rows.alpha], "verdict": t.rows.verdict})
    out.index = list(t.rows.analysis)
    return out
