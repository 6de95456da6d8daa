"""The report's descriptive statistics, after rliable (Agarwal et al., 2021): scores normalised
per env, the interquartile mean, the probability of improvement, and their stratified bootstrap
intervals. Descriptive only: which row is ahead is verdicts.py's to say. No JAX.
"""

from __future__ import annotations

import contextlib
import warnings

import numpy as np
import pandas as pd

from ermrl.core.config import RANDOM
from ermrl.reports.report import label


def normalised(sc: pd.DataFrame) -> pd.DataFrame:
    """Final returns rescaled per env: 0 is the random policy's mean (the lowest run's return
    when there is no random row) and 1 the best row's mean. Where no row beats random (a task
    the runs were too short to learn), the spread of the row means is the unit instead. Not the
    lowest row's mean as 0: where rows are close (two arms 40 apart, runs 3000 apart) that unit
    blows every run's score up to tens."""
    out = []
    for _, g in sc.groupby("env"):
        means = g.groupby("label")["final"].mean()
        rnd = g[g.algo == RANDOM]["final"]
        lo = rnd.mean() if len(rnd) else g["final"].min()
        unit = means.max() - lo
        if unit <= 0:
            unit = (means.max() - means.min()) or 1.0
        out.append(g.assign(score=(g["final"] - lo) / unit))
    return pd.concat(out)


def matrix(g: pd.DataFrame, envs: list[str], col: str) -> np.ndarray | None:
    """runs x tasks, keeping the seeds finished on every env (stratified bootstrap needs a
    rectangle)."""
    per_env = [g[g.env == e].sort_values("seed")[col].to_numpy(float) for e in envs]
    n = min(len(v) for v in per_env)
    return None if n == 0 else np.stack([v[:n] for v in per_env], axis=1)


def iqm(scores: np.ndarray) -> np.ndarray:
    """rliable's aggregate_iqm (scipy's trim_mean over all runs and tasks, 25% cut each side) in
    plain numpy: the bootstrap calls it thousands of times."""
    x = np.sort(scores, axis=None)
    cut = int(0.25 * x.size)
    return np.array([x[cut:x.size - cut].mean()])


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """rliable's probability_of_improvement (Mann-Whitney U / (n m), averaged over tasks) in plain
    numpy: P(X > Y) + P(X = Y) / 2 per task."""
    gt = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    eq = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return float(np.mean(gt + 0.5 * eq))


@contextlib.contextmanager
def global_numpy_seed(seed: int):
    """rliable 1.2's bootstraps draw their resamples from numpy's global RNG (`np.random.choice`)
    and ignore the `random_state` they are handed, so a report's CIs changed from one run to the
    next. Each estimate is made with the global RNG seeded, and the caller's state put back."""
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(saved)


def interval(scores: dict, func, reps: int, seed: int):
    """rliable's stratified-bootstrap estimate, the same for the same scores and seed whatever
    was estimated before it."""
    from rliable import library as rly

    with global_numpy_seed(seed):
        return rly.get_interval_estimates(scores, func, reps=reps,
                                          random_state=np.random.RandomState(seed))


def aggregates(sc: pd.DataFrame, reps: int, seed: int,
               against: str | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """IQM of normalised final returns with 95% stratified-bootstrap CIs per row, and the
    probability that each variant improves on its algorithm's base (rliable), and on its
    algorithm's `against` variant when one is named."""
    # arch (under rliable) warns that RandomState is deprecated; it is what rliable passes on.
    warnings.filterwarnings("ignore", category=FutureWarning, module="arch")
    sc = normalised(sc)
    learners = sc[sc.algo != RANDOM]
    envs = sorted(learners.env.unique())
    mats = {lab: m for lab, g in learners.groupby("label", sort=False)
            if (m := matrix(g, envs, "score")) is not None}
    rows = []
    for lab, m in mats.items():
        point, ci = interval({lab: m}, iqm, reps, seed)
        rows.append(dict(row=lab, iqm=point[lab][0], ci_low=ci[lab][0][0], ci_high=ci[lab][1][0],
                         runs=m.shape[0], tasks=m.shape[1]))
    pois = []
    for other in ("base", *([against] if against not in (None, "base") else [])):
        for lab, g in learners.groupby("label", sort=False):
            algo, variant = g.algo.iloc[0], g.variant.iloc[0]
            ref = label(algo, other)
            if variant == other or ref not in mats or lab not in mats:
                continue
            x, y = mats[lab], mats[ref]
            n = min(len(x), len(y))  # rliable's PoI needs as many runs on each side
            pair = {f"{lab} > {ref}": (x[:n], y[:n])}
            point, ci = interval(pair, probability_of_improvement, reps, seed)
            k = next(iter(pair))
            lo, hi = np.ravel(ci[k])
            pois.append(dict(comparison=k, p=float(point[k]), ci_low=float(lo), ci_high=float(hi),
                             runs=n, tasks=len(envs)))
    return pd.DataFrame(rows), pd.DataFrame(pois)
