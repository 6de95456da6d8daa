"""The report's verdicts: the declared analysis (analysis.py) applied to the finished runs.

For each planned comparison `X > Y` (one algorithm, one env): the difference of the metric's
means with Welch's 95% interval, the two-sided permutation p-value of that difference over seeds
(exact over every split when there are at most 20,000, else 20,000 random splits with a fixed
seed), Holm's adjustment over the whole family, and the verdict: `ahead` / `behind` where the
adjusted p is below alpha, else `not distinguishable`; and the seeds a side that the observed
difference and spread would need for 80% power at alpha / (the family's size), never fewer than
the permutation test needs to reach that level at all. With `stages`, each stage is judged on the
first `stages[k]` seeds of each arm at `alphas[k]`; a comparison decided at a stage keeps that
verdict. This is the only place the report says that one row is ahead of another. No JAX.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from ermrl.analysis import Analysis

MAX_EXACT = 20_000
DRAWS = 20_000
AHEAD, BEHIND, NOT = "ahead", "behind", "not distinguishable"


# -- the statistics ------------------------------------------------------------------------------
def split_masks(nx: int, ny: int, draws: int = DRAWS, seed: int = 0,
                max_exact: int = MAX_EXACT) -> tuple[np.ndarray, bool]:
    """Which of the nx + ny pooled runs go to X, one row per split: every split (exact) when
    there are at most max_exact, else `draws` random ones. Returns (masks, exact)."""
    n = nx + ny
    if math.comb(n, nx) <= max_exact:
        masks = np.zeros((math.comb(n, nx), n))
        for i, idx in enumerate(itertools.combinations(range(n), nx)):
            masks[i, list(idx)] = 1.0
        return masks, True
    rng = np.random.default_rng(seed)
    order = np.argsort(rng.random((draws, n)), axis=1)
    masks = np.zeros((draws, n))
    np.put_along_axis(masks, order[:, :nx], 1.0, axis=1)
    return masks, False


def permutation_p(x: np.ndarray, y: np.ndarray, draws: int = DRAWS, seed: int = 0,
                  max_exact: int = MAX_EXACT) -> np.ndarray:
    """Two-sided permutation p-values of mean(x) - mean(y). x: (..., nx), y: (..., ny), many
    tests at once along the leading axes. Exact: the share of splits whose |difference| is at
    least the observed one (the observed split is one of them). Random: (1 + count) /
    (draws + 1)."""
    x, y = np.atleast_2d(np.asarray(x, float)), np.atleast_2d(np.asarray(y, float))
    nx, ny = x.shape[-1], y.shape[-1]
    pooled = np.concatenate([x, y], axis=-1)
    lead = pooled.shape[:-1]
    pooled = pooled.reshape(-1, nx + ny)
    masks, exact = split_masks(nx, ny, draws, seed, max_exact)
    count = np.empty(len(pooled))
    step = max(1, 2**23 // len(masks))  # a few tens of MB of splits at a time
    for i in range(0, len(pooled), step):
        chunk = pooled[i:i + step]
        sx = chunk @ masks.T  # (tests, splits): the sum of X under each split
        total = chunk.sum(axis=-1, keepdims=True)
        diffs = np.abs(sx / nx - (total - sx) / ny)
        obs = np.abs(chunk[:, :nx].mean(axis=-1) - chunk[:, nx:].mean(axis=-1))[:, None]
        scale = np.abs(chunk).max(axis=-1, keepdims=True) + 1.0
        count[i:i + step] = (diffs >= obs - 1e-9 * scale).sum(axis=-1)  # rounding ties: extreme
    p = count / len(masks) if exact else (count + 1) / (len(masks) + 1)
    return p.reshape(lead)


def smallest_p(nx: int, ny: int, draws: int = DRAWS, max_exact: int = MAX_EXACT) -> float:
    """The smallest two-sided permutation p the design can give: a complete separation counts
    itself (and its mirror when the arms are of one size)."""
    splits = math.comb(nx + ny, nx)
    if splits > max_exact:
        return 1 / (draws + 1)
    return (2 if nx == ny else 1) / splits


def reachable_seeds(level: float) -> int:
    """The fewest seeds a side at which a complete separation gives a permutation p below
    level: fewer can never be called ahead or behind, whatever the effect."""
    n = 2
    while smallest_p(n, n) >= level:
        n += 1
    return n


def holm(p: np.ndarray) -> np.ndarray:
    """Holm's step-down adjustment: the k-th smallest p times (m - k + 1), made monotone."""
    p = np.asarray(p, float)
    m = len(p)
    order = np.argsort(p, kind="stable")
    adj = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * p[order]))
    out = np.empty(m)
    out[order] = adj
    return out


def welch(x: np.ndarray, y: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """mean(x) - mean(y) and Welch's interval (Welch-Satterthwaite degrees of freedom)."""
    d = float(np.mean(x) - np.mean(y))
    vx, vy = np.var(x, ddof=1) / len(x), np.var(y, ddof=1) / len(y)
    se = math.sqrt(vx + vy)
    if se == 0:
        return d, d, d
    df = (vx + vy) ** 2 / (vx**2 / (len(x) - 1) + vy**2 / (len(y) - 1))
    h = float(stats.t.ppf(0.5 + level / 2, df)) * se
    return d, d - h, d + h


def seeds_for_power(x: np.ndarray, y: np.ndarray, alpha: float, power: float = 0.8) -> int | None:
    """Seeds per arm at which the observed difference and spreads would be detected with the
    given power at a two-sided level alpha (normal approximation of Welch's test); None for a
    zero difference."""
    d = float(np.mean(x) - np.mean(y))
    if d == 0:
        return None
    z = stats.norm.ppf(1 - alpha / 2) + stats.norm.ppf(power)
    spread = np.var(x, ddof=1) + np.var(y, ddof=1)
    return max(2, math.ceil(z**2 * spread / d**2))


# -- the metric ----------------------------------------------------------------------------------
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


def _stage(analysis: Analysis, n: int) -> list[tuple[int, int, float]]:
    """(stage number, seeds used, alpha) for every stage n seeds reach; one pseudo-stage of all
    seeds without stages."""
    if not analysis.stages:
        return [(0, n, analysis.alpha)] if n >= 2 else []
    return [(k + 1, s, a) for k, (s, a) in enumerate(zip(analysis.stages, analysis.alphas))
            if n >= s]


def _cells(sc: pd.DataFrame, pairs: list[tuple[str, str]]) -> list[tuple[str, str, str, str]]:
    """(algo, env, x, y) for every planned pair both of whose arms have finished runs."""
    learners = sc[sc.algo != "random"]
    out = []
    for (algo, env), g in learners.groupby(["algo", "env"], sort=True):
        have = set(g.variant)
        out += [(algo, env, x, y) for x, y in pairs if x in have and y in have]
    return out


def family(sc: pd.DataFrame, evals: pd.DataFrame, analysis: Analysis,
           extra: list[tuple[str, str]] | None = None, seed: int = 0) -> Family:
    """The planned comparisons (plus `extra`, e.g. --against's) judged on the finished runs."""
    variants = list(dict.fromkeys(sc[sc.algo != "random"].variant))
    pairs = list(dict.fromkeys(analysis.pairs(variants)))
    pairs += [(x, y) for x, y in dict.fromkeys(extra or []) if (x, y) not in pairs
              and (y, x) not in pairs]  # 'base > erm' is 'erm > base' read the other way
    values = metric_scores(sc, evals, analysis.metric)
    sc = sc.assign(value=sc.name.map(values))
    cells = _cells(sc, pairs)
    arms = {(a, e, v): g.sort_values("seed").value.to_numpy(float)
            for (a, e, v), g in sc.groupby(["algo", "env", "variant"])}
    looks: dict[int, list[dict]] = {}  # stage -> rows judged at it
    for algo, env, x, y in cells:
        xs, ys = arms[(algo, env, x)], arms[(algo, env, y)]
        for stage, n, alpha in _stage(analysis, min(len(xs), len(ys))):
            looks.setdefault(stage, []).append(_row(algo, env, x, y, xs[:n], ys[:n], stage, alpha,
                                                    seed))
    judged: dict[tuple, dict] = {}
    for stage in sorted(looks):
        rows = looks[stage]
        adj = holm(np.array([r["p"] for r in rows]))
        for r, a in zip(rows, adj):
            key = (r["algo"], r["env"], r["x"], r["y"])
            r["p_holm"] = float(a)
            r["verdict"] = (NOT if a >= r["alpha"] else AHEAD if r["diff"] > 0 else BEHIND)
            level = r["alpha"] / len(rows)  # Bonferroni's level, Holm's first step
            need = seeds_for_power(r.pop("_x"), r.pop("_y"), level)
            r["power_seeds"] = None if need is None else max(need, reachable_seeds(level))
            if key not in judged or judged[key]["verdict"] == NOT:
                judged[key] = r
    for algo, env, x, y in cells:  # planned, with too few seeds for the first stage
        if (algo, env, x, y) not in judged:
            n = min(len(arms[(algo, env, x)]), len(arms[(algo, env, y)]))
            need = (f"stage 1 needs {analysis.stages[0]}" if analysis.stages else "the test needs 2")
            judged[(algo, env, x, y)] = dict(algo=algo, env=env, x=x, y=y, n_x=n, n_y=n,
                                             stage=0, verdict=f"no verdict: {need} seeds a side, "
                                             f"{n} done")
    rows = pd.DataFrame([judged[c] for c in cells]) if cells else pd.DataFrame()
    return Family(rows, _notes(sc, analysis, pairs, cells, arms))


def _row(algo: str, env: str, x: str, y: str, xs: np.ndarray, ys: np.ndarray, stage: int,
         alpha: float, seed: int) -> dict:
    d, lo, hi = welch(xs, ys)
    return dict(algo=algo, env=env, x=x, y=y, n_x=len(xs), n_y=len(ys), mean_x=float(xs.mean()),
                mean_y=float(ys.mean()), diff=d, ci_low=lo, ci_high=hi,
                p=float(permutation_p(xs, ys, seed=seed)[0]), stage=stage, alpha=alpha,
                min_p=smallest_p(len(xs), len(ys)), _x=xs, _y=ys)


def _notes(sc: pd.DataFrame, analysis: Analysis, pairs: list, cells: list, arms: dict) -> list[str]:
    when = {"before": "declared before the runs", "after": "declared after the runs (post hoc: "
            "chosen knowing the results, so its p-values are descriptive)",
            "none": "not declared in advance: the defaults (every variant against its "
            "algorithm's base)"}[analysis.declared]
    stages = ("" if not analysis.stages else "; stages of " + ", ".join(
        f"{s} seeds at alpha {a:g}" for s, a in zip(analysis.stages, analysis.alphas)))
    notes = [f"The analysis was {when}. Metric: {analysis.describe_metric()} "
             f"({analysis.metric}); {len(cells)} comparisons, Holm-corrected over the family at "
             f"alpha {analysis.alpha:g}{stages}."]
    if not cells:
        notes.append("No planned comparison has finished runs on both of its arms." if pairs
                     else "No comparison is planned (no base variant, no compare list).")
        return notes
    m = len(cells)
    alpha = analysis.alphas[-1] if analysis.stages else analysis.alpha
    best = min(smallest_p(len(arms[(a, e, x)]), len(arms[(a, e, y)])) for a, e, x, y in cells)
    if m * best >= alpha:
        notes.append(f"At these seed counts the smallest two-sided permutation p is {best:.4f}; "
                     f"Holm's first step over {m} comparisons needs p < {alpha:g}/{m} = "
                     f"{alpha / m:.4f}, so no comparison can be called ahead or behind: every "
                     f"verdict here is 'not distinguishable' by design.")
    for env, g in sc[sc.algo != "random"].groupby("env", sort=True):
        groups = [v.value.to_numpy(float) for _, v in g.groupby(["algo", "variant"])]
        if len(groups) >= 2 and all(len(v) >= 2 for v in groups):
            try:
                h, p = stats.kruskal(*groups)
            except ValueError:  # every value equal
                continue
            notes.append(f"{env}: Kruskal-Wallis over the {len(groups)} learner arms, H = "
                         f"{h:.2f}, p = {p:.3f}.")
    return notes


# -- the shown table -----------------------------------------------------------------------------
def _fmt(x: float) -> str:
    return f"{x:.0f}" if abs(x) >= 100 else f"{x:.1f}"


def _p(x: float) -> str:
    return f"{x:.4f}" if x >= 0.0001 else f"{x:.1e}"


def shown(fam: Family, label: Callable[[str, str], str]) -> dict[str, pd.DataFrame]:
    """One table per env: comparison, seeds, the arms' means, the difference with Welch's CI, p,
    Holm's p, the verdict and the seeds per arm for 80% power."""
    out: dict[str, pd.DataFrame] = {}
    if fam.rows.empty:
        return out
    staged = (fam.rows.stage > 0).any()
    for env, g in fam.rows.groupby("env", sort=True):
        rows = []
        for r in g.itertuples():
            if r.stage == 0 and r.verdict.startswith("no verdict"):
                cols = ["–"] * 6 + [r.verdict, "–"]
            else:
                cols = [_fmt(r.mean_x), _fmt(r.mean_y),
                        f"{_fmt(r.diff)} [{_fmt(r.ci_low)}, {_fmt(r.ci_high)}]", _p(r.p),
                        _p(r.p_holm), f"{r.alpha:g}", r.verdict,
                        "–" if pd.isna(r.power_seeds) else str(int(r.power_seeds))]
            rows.append([f"{label(r.algo, r.x)} > {label(r.algo, r.y)}", f"{r.n_x} / {r.n_y}",
                         *cols] + ([f"{r.stage}"] if staged else []))
        names = ["seeds", "mean X", "mean Y", "X - Y [Welch 95% CI]", "p (permutation)",
                 "p (Holm)", "alpha", "verdict", "seeds a side for 80% power",
                 *(["stage"] if staged else [])]
        t = pd.DataFrame([r[1:] for r in rows], columns=names, index=[r[0] for r in rows])
        out[str(env)] = t
    return out
