"""The report's verdicts: the declared analysis (analysis.py) applied to the finished runs.

For each planned comparison `X > Y` (one algorithm, one env): the difference of the metric's
means with Welch's 95% interval, the two-sided permutation p-value of that difference over seeds
(exact over every split when there are at most 20,000, else 20,000 random splits with a fixed
seed), Holm's adjustment over the whole family, and the verdict: `ahead` / `behind` where the
adjusted p is below alpha, else `not distinguishable`; and the seeds a side that the observed
difference and spread would need for 80% power at alpha / (the family's size), never fewer than
the permutation test needs to reach that level at all. With `stages`, stage k is judged at
`alphas[k]` on the `stages[k]` smallest planned seeds of each arm (the grid's, from the sweep's
manifest), and only once every one of them has finished on both arms: a later seed that happens
to finish first never stands in for a missing one. A comparison decided at a stage keeps that
verdict. This is the only place the report says that one row is ahead of another. No JAX.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from ermrl.core.config import RANDOM
from ermrl.reports.report import _num
from ermrl.reports.significance import (
    holm,
    permutation_p,
    reachable_seeds,
    seeds_for_power,
    smallest_p,
    welch,
)
from ermrl.studies.analysis import Analysis

AHEAD, BEHIND, NOT = "ahead", "behind", "not distinguishable"


def metric_scores(sc: pd.DataFrame, evals: pd.DataFrame, metric: str) -> pd.Series:
    """Each finished run's value of the declared metric, by run name."""
    g = evals[evals.name.isin(sc.name)].sort_values("step", kind="stable").groupby("name")
    col = g["mean_return"]
    if metric == "final":
        return col.last()
    if metric == "mean_all":
        return col.mean()
    k = int(metric.split(":")[1])
    return col.apply(lambda s: float(s.iloc[-k:].mean()))


# -- the verdict table ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Family:
    """The verdict rows, plus what the report says around them."""

    rows: pd.DataFrame
    notes: list[str]


def _looks(analysis: Analysis) -> list[tuple[int, int | None, float]]:
    """(stage number, seeds used per arm, alpha): one look at every finished seed (stage 0)
    without stages."""
    if not analysis.stages:
        return [(0, None, analysis.alpha)]
    return [(k + 1, s, a) for k, (s, a) in enumerate(zip(analysis.stages, analysis.alphas))]


def _cells(sc: pd.DataFrame, pairs: list[tuple[str, str]]) -> list[tuple[str, str, str, str]]:
    """(algo, env, x, y) for every pair both of whose arms have finished runs."""
    learners = sc[sc.algo != RANDOM]
    out = []
    for (algo, env), g in learners.groupby(["algo", "env"], sort=True):
        have = set(g.variant)
        out += [(algo, env, x, y) for x, y in pairs if x in have and y in have]
    return out


Arms = dict[tuple[str, str, str], pd.Series]  # the metric's value of each finished run, by seed
Planned = dict[tuple[str, str, str], tuple[int, ...]]  # the seeds the grid asked of each arm


def family(sc: pd.DataFrame, evals: pd.DataFrame, analysis: Analysis,
           extra: list[tuple[str, str]] | None = None, seed: int = 0,
           planned: Planned | None = None) -> Family:
    """The planned comparisons judged on the finished runs, Holm over the planned family; the
    `extra` pairs (--against's) that the plan lacks form a second family of their own, so they
    never change a planned verdict. `planned`: the seeds the grid asked of each (algo, env,
    variant), which fix each stage's seeds; without stages, a comparison whose arms have not all
    finished is interim. Without `planned`, each arm's finished seeds stand for its plan."""
    variants = list(dict.fromkeys(sc[sc.algo != RANDOM].variant))
    pairs = list(dict.fromkeys(analysis.pairs(variants)))
    others = [(x, y) for x, y in dict.fromkeys(extra or []) if (x, y) not in pairs
              and (y, x) not in pairs]  # 'base > erm' is 'erm > base' read the other way
    sc = sc.assign(value=sc.name.map(metric_scores(sc, evals, analysis.metric)))
    arms = {(a, e, v): g.set_index("seed").value.astype(float).sort_index()
            for (a, e, v), g in sc.groupby(["algo", "env", "variant"])}
    rows = _judge(_cells(sc, pairs), arms, analysis, planned or {}, seed, "planned")
    rows += _judge(_cells(sc, others), arms, analysis, planned or {}, seed, "--against")
    table = pd.DataFrame(rows)
    return Family(table, _notes(sc, analysis, pairs, table, planned or {}))


def _judge(cells: list, arms: Arms, analysis: Analysis, planned: Planned, seed: int,
           name: str) -> list[dict]:
    """One family's rows: at each look, Holm over all m of its comparisons (one not tested at
    that look counts as p = 1, so m never shrinks); a comparison decided at a look keeps it."""
    judged: dict[tuple, dict] = {}
    for look in _looks(analysis):
        for r in _look(cells, arms, look, planned, seed, name):
            key = (r["algo"], r["env"], r["x"], r["y"])
            if key not in judged or judged[key]["verdict"] not in (AHEAD, BEHIND):
                judged[key] = r
    for r in judged.values():  # an undecided look before the last is not the design's end
        if r["verdict"] == NOT and 0 < r["stage"] < len(analysis.stages):
            k = r["stage"]
            r["verdict"] = (f"{NOT} at stage {k} of {len(analysis.stages)}; the plan's next look: "
                            f"{analysis.stages[k]} seeds a side at alpha {analysis.alphas[k]:g}")
    for algo, env, x, y in cells:  # the first look's seeds are not all done
        if (algo, env, x, y) not in judged:
            nx, ny = len(arms[(algo, env, x)]), len(arms[(algo, env, y)])
            judged[(algo, env, x, y)] = dict(algo=algo, env=env, x=x, y=y, n_x=nx, n_y=ny,
                                             stage=0, family=name, verdict="no verdict: " + _short(
                                                 (algo, env), (x, y), arms, analysis, planned))
    return [judged[c] for c in cells]


def _stage_seeds(key: tuple[str, str, str], arms: Arms, planned: Planned, n: int) -> list[int]:
    """The seeds of one arm that a look at n seeds a side uses: its n smallest planned ones."""
    return sorted(set(planned.get(key) or arms[key].index))[:n]


def _short(cell: tuple[str, str], pair: tuple[str, str], arms: Arms, analysis: Analysis,
           planned: Planned) -> str:
    """Why the first look cannot judge a comparison yet, naming the missing planned seeds."""
    nx, ny = (len(arms[(*cell, v)]) for v in pair)
    if not analysis.stages:
        return f"the test needs 2 seeds a side, {min(nx, ny)} done"
    n = analysis.stages[0]
    want = {v: _stage_seeds((*cell, v), arms, planned, n) for v in pair}
    missing = {v: [s for s in w if s not in arms[(*cell, v)].index] for v, w in want.items()}
    if any(len(w) < n for w in want.values()):  # fewer planned seeds than the stage
        return f"stage 1 needs {n} seeds a side, {min(nx, ny)} done"
    same = want[pair[0]] == want[pair[1]]
    seeds = (f"seeds {', '.join(map(str, want[pair[0]]))} of each arm" if same
             else f"each arm's {n} smallest planned seeds")
    return (f"stage 1 needs {seeds}; not done: " + "; ".join(
        f"{v} seed{'s' if len(m) > 1 else ''} {', '.join(map(str, m))}"
        for v, m in missing.items() if m))


def _look(cells: list, arms: Arms, look: tuple[int, int | None, float], planned: Planned,
          seed: int, name: str) -> list[dict]:
    """The comparisons one look can test (at a stage, each arm's n smallest planned seeds, all
    finished; every finished seed without stages, interim while the grid's seeds are not all
    done)."""
    stage, n, alpha = look
    if not cells:
        return []
    tested = []
    for algo, env, x, y in cells:
        kx, ky = (algo, env, x), (algo, env, y)
        if n is None:
            xs, ys = arms[kx].to_numpy(), arms[ky].to_numpy()
            if min(len(xs), len(ys)) < 2:
                continue
        else:
            sx, sy = _stage_seeds(kx, arms, planned, n), _stage_seeds(ky, arms, planned, n)
            if len(sx) < n or len(sy) < n or not (set(sx) <= set(arms[kx].index)
                                                  and set(sy) <= set(arms[ky].index)):
                continue
            xs, ys = arms[kx].loc[sx].to_numpy(), arms[ky].loc[sy].to_numpy()
        r = _row(algo, env, x, y, xs, ys, stage, alpha, seed, name)
        todo = [set(planned.get(k, ())) - set(arms[k].index) for k in (kx, ky)]
        if n is None and any(todo):  # here xs, ys are every finished seed
            r["verdict"] = (f"interim: {len(xs)}/{len(xs) + len(todo[0])} and "
                            f"{len(ys)}/{len(ys) + len(todo[1])} planned seeds")
            r["p_holm"] = float("nan")
        tested.append(r)
    final = [r for r in tested if "verdict" not in r]
    m = len(cells)
    for r, a in zip(final, holm(np.array([r["p"] for r in final] + [1.0] * (m - len(final))))):
        r["p_holm"] = float(a)
        r["verdict"] = NOT if a >= alpha else AHEAD if r["diff"] > 0 else BEHIND
    level = alpha / m  # Bonferroni's level, Holm's first step
    floor = reachable_seeds(level)
    for r in tested:
        need = seeds_for_power(r.pop("_x"), r.pop("_y"), level)
        r["power_seeds"] = None if need is None or floor is None else max(need, floor)
    return tested


def _row(algo: str, env: str, x: str, y: str, xs: np.ndarray, ys: np.ndarray, stage: int,
         alpha: float, seed: int, name: str) -> dict:
    d, lo, hi = welch(xs, ys)
    return dict(algo=algo, env=env, x=x, y=y, n_x=len(xs), n_y=len(ys), mean_x=float(xs.mean()),
                mean_y=float(ys.mean()), diff=d, ci_low=lo, ci_high=hi,
                p=float(permutation_p(xs, ys, seed=seed)[0]), stage=stage, alpha=alpha,
                min_p=smallest_p(len(xs), len(ys)), family=name, _x=xs, _y=ys)


def _notes(sc: pd.DataFrame, analysis: Analysis, pairs: list, rows: pd.DataFrame,
           planned: Planned) -> list[str]:
    when = {"before": "declared before the runs", "after": "declared after the runs (post hoc: "
            "chosen knowing the results, so its p-values are descriptive)",
            "none": "not declared in advance: the defaults (every variant against its "
            "algorithm's base)"}[analysis.declared]
    stages = ("" if not analysis.stages else "; stages of " + ", ".join(
        f"{s} seeds at alpha {a:g}" for s, a in zip(analysis.stages, analysis.alphas)))
    plan = rows[rows.family == "planned"] if len(rows) else rows
    declared = ", ".join(f"{x} > {y}" for x, y in pairs) or "none"
    notes = [f"The analysis was {when}. Metric: {analysis.describe_metric()} "
             f"({analysis.metric}); planned, in each algorithm and env: {declared}; "
             f"{len(plan)} comparison{'' if len(plan) == 1 else 's'} (a pair in an algorithm "
             f"and env) with finished runs on both arms, Holm-corrected over that family at "
             f"alpha {analysis.alpha:g}{stages}."]
    if len(rows) > len(plan):
        notes.append(f"The {len(rows) - len(plan)} comparisons that --against adds are not in the "
                     "plan: they form a family of their own (Holm over them alone) and change no "
                     "planned verdict.")
    if plan.empty:
        notes.append("No planned comparison has finished runs on both of its arms." if pairs
                     else "No comparison is planned (no base variant, no compare list).")
    elif "min_p" in plan and plan.min_p.notna().any():
        m, tested = len(plan), plan[plan.min_p.notna()]
        best, alpha = float(tested.min_p.min()), float(tested.alpha.max())
        if m * best >= alpha:
            notes.append(f"At these seed counts the smallest two-sided permutation p is "
                         f"{best:.4f}; Holm's first step over {m} comparisons needs p < "
                         f"{alpha:g}/{m} = {alpha / m:.4f}, so no comparison can be called ahead "
                         f"or behind: every verdict here is 'not distinguishable' by design.")
    for (algo, env), g in sc[sc.algo != RANDOM].groupby(["algo", "env"], sort=True):
        groups = [v.value.to_numpy(float) for _, v in g.groupby("variant")]
        if len(groups) >= 3 and all(len(v) >= 2 for v in groups):
            try:
                h, p = stats.kruskal(*groups)
            except ValueError:  # every value equal
                continue
            have = {v: set(x.seed) for v, x in g.groupby("variant")}
            interim = any(set(want) - have.get(v, set()) for (a, e, v), want in planned.items()
                          if (a, e) == (algo, env))
            notes.append(f"{env}, {algo.upper()}: Kruskal-Wallis over its {len(groups)} arms, "
                         f"H = {h:.2f}, p = {_p(p)} (names no pair" + (
                             "; interim, as the planned seeds are not all done" if interim
                             else "") + ").")
    return notes


# -- the shown table -----------------------------------------------------------------------------
def _p(x: float) -> str:
    return f"{x:.4f}" if x >= 0.0001 else f"{x:.1e}"


def shown(fam: Family, label: Callable[[str, str], str]) -> dict[str, pd.DataFrame]:
    """One table per env: comparison, seeds, the arms' means, the difference with Welch's CI, p,
    Holm's p, the verdict and the seeds per arm for 80% power."""
    out: dict[str, pd.DataFrame] = {}
    if fam.rows.empty:
        return out
    staged = (fam.rows.stage > 0).any()
    families = (fam.rows.family != "planned").any()
    for env, g in fam.rows.groupby("env", sort=True):
        rows = []
        for r in g.itertuples():
            if r.stage == 0 and r.verdict.startswith("no verdict"):
                cols = ["–"] * 6 + [r.verdict, "–"]
            else:
                cols = [_num(r.mean_x), _num(r.mean_y),
                        f"{_num(r.diff)} [{_num(r.ci_low)}, {_num(r.ci_high)}]", _p(r.p),
                        "–" if pd.isna(r.p_holm) else _p(r.p_holm), f"{r.alpha:g}", r.verdict,
                        "–" if pd.isna(r.power_seeds) else str(int(r.power_seeds))]
            rows.append([f"{label(r.algo, r.x)} > {label(r.algo, r.y)}", f"{r.n_x} / {r.n_y}",
                         *cols] + ([f"{r.stage}"] if staged else [])
                        + ([r.family] if families else []))
        names = ["seeds", "mean X", "mean Y", "X - Y [Welch 95% CI]", "p (permutation)",
                 "p (Holm)", "alpha", "verdict", "seeds a side for 80% power",
                 *(["stage"] if staged else []), *(["family"] if families else [])]
        t = pd.DataFrame([r[1:] for r in rows], columns=names, index=[r[0] for r in rows])
        out[str(env)] = t
    return out
