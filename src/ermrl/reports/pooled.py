"""The pooled test of one comparison over many cells (an `[analysis.pooled]` table): does `X`
differ from `Y` over a whole table of (algorithm, env) cells, where each cell alone has too few
seeds to decide anything?

The statistic is the mean over cells of each cell's standardised difference,

    T = (1 / C) * sum_c (mean(X_c) - mean(Y_c)) / s_c,

with s_c the standard deviation (ddof 1) of all of cell c's runs, both arms together. The scale
ignores the labels, so it is the same under every relabelling within the cell: the permutation
distribution below is then exact for T, with no scale estimated from the observed arms and
reused (which inflates the false-positive rate). Each cell weighs the same, whatever its task's
return units.

The test is stratified: arm labels are exchanged only within a cell, every split of a cell's runs
equally likely, cells independent. Two-sided p: the share of relabellings whose |T| is at least
the observed one; exact (every combination of every cell's splits) when there are at most
MAX_EXACT combinations, else DRAWS random ones with a fixed seed, p = (1 + count) / (DRAWS + 1).
Its null is that within each cell the runs of both arms are exchangeable (one distribution);
rejecting it says the arms differ in at least one cell, and T's sign gives the direction of the
cells' average standardised difference, not that every cell moves the same way. The runs are
taken as independent; where the two arms of a seed share their initial networks and env seeds,
`paired_p` (sign flips within each seed's pair) is the check that uses the pairing.

Beside it: the estimate T with a 95% stratified-bootstrap percentile interval (each arm of each
cell resampled with replacement, s_c recomputed), and van Elteren's stratified rank-sum test (each
cell's rank sum of X weighted by 1 / (N_c + 1), the normal approximation with ties corrected), a
sensitivity check that uses ranks only. Pure numpy/scipy; tests/unit/test_pooled.py checks each
against hand-worked cases, a null simulation and a planted effect. No JAX.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from ermrl.reports.significance import DRAWS, MAX_EXACT, holm, split_masks

Cell = tuple[np.ndarray, np.ndarray]  # (X's runs, Y's runs) of one cell
BOOT = 2000


def _scale(x: np.ndarray, y: np.ndarray) -> float:
    """s_c: the spread of every run of the cell, labels ignored (0 when they are all equal)."""
    return float(np.std(np.concatenate([x, y]), ddof=1))


@functools.lru_cache(maxsize=64)
def _all_splits(nx: int, ny: int, max_exact: int) -> np.ndarray:
    """Every split of a cell's runs (cached: a simulation asks for the same few shapes)."""
    masks = split_masks(nx, ny, max_exact=max_exact)[0]
    masks.setflags(write=False)
    return masks


def _split_values(x: np.ndarray, y: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """The cell's standardised difference under each split (a row of masks: 1 = goes to X)."""
    s = _scale(x, y)
    if s == 0:
        return np.zeros(len(masks))
    pooled = np.concatenate([x, y])
    nx, ny = len(x), len(y)
    sx = masks @ pooled
    return (sx / nx - (pooled.sum() - sx) / ny) / s


def statistic(cells: Sequence[Cell]) -> float:
    """T: the mean over cells of (mean X - mean Y) / s_c."""
    return float(np.mean([0.0 if (s := _scale(x, y)) == 0 else (x.mean() - y.mean()) / s
                          for x, y in cells]))


def pooled_p(cells: Sequence[Cell], draws: int = DRAWS, seed: int = 0,
             max_exact: int = MAX_EXACT) -> tuple[float, bool]:
    """The two-sided stratified permutation p of T, and whether it is exact."""
    cells = [(np.asarray(x, float), np.asarray(y, float)) for x, y in cells]
    if any(min(len(x), len(y)) < 1 for x, y in cells) or not cells:
        raise ValueError("every cell needs at least one run on each arm")
    rng = np.random.default_rng(seed)
    per_cell = [math.comb(len(x) + len(y), len(x)) for x, y in cells]
    obs = abs(statistic(cells))
    tol = 1e-9 * (1.0 + obs)  # rounding ties count as extreme
    if math.prod(per_cell) <= max_exact:
        values = [_split_values(x, y, _all_splits(len(x), len(y), max_exact))
                  for x, y in cells]
        total = np.zeros(1)
        for v in values:  # every combination of the cells' splits, summed cell by cell
            total = (total[:, None] + v[None, :]).ravel()
        return float(np.mean(np.abs(total / len(cells)) >= obs - tol)), True
    total = np.zeros(draws)
    for x, y in cells:
        if math.comb(len(x) + len(y), len(x)) <= max_exact:  # one of the cell's splits per draw
            v = _split_values(x, y, _all_splits(len(x), len(y), max_exact))
            total += v[rng.integers(0, len(v), draws)]
        else:
            masks, _ = split_masks(len(x), len(y), draws, int(rng.integers(2**32)), max_exact=0)
            total += _split_values(x, y, masks)
    count = int(np.sum(np.abs(total / len(cells)) >= obs - tol))
    return (count + 1) / (draws + 1), False


def interval(cells: Sequence[Cell], reps: int = BOOT, seed: int = 0,
             level: float = 0.95) -> tuple[float, float]:
    """T's stratified-bootstrap percentile interval: each arm of each cell resampled with
    replacement, every cell's scale recomputed from its resampled runs. With five seeds a side
    it is approximate (small-sample bootstrap intervals run narrow)."""
    rng = np.random.default_rng(seed)
    total = np.zeros(reps)
    for x, y in cells:
        x, y = np.asarray(x, float), np.asarray(y, float)
        bx = x[rng.integers(0, len(x), (reps, len(x)))]
        by = y[rng.integers(0, len(y), (reps, len(y)))]
        s = np.std(np.concatenate([bx, by], axis=1), axis=1, ddof=1)
        d = bx.mean(axis=1) - by.mean(axis=1)
        total += np.divide(d, s, out=np.zeros(reps), where=s > 0)
    total /= len(cells)
    lo, hi = np.quantile(total, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def paired_p(cells: Sequence[Cell], draws: int = DRAWS, seed: int = 0,
             max_exact: int = MAX_EXACT) -> tuple[float, bool]:
    """The two-sided sign-flip p of T where X's and Y's runs pair by seed (x[i] and y[i] share
    their initial networks and env seeds): within each pair the arms swap or not, each with
    probability 1/2, independently; s_c is unchanged by a swap. Exact over every combination of
    signs when there are at most max_exact, else `draws` random ones."""
    cells = [(np.asarray(x, float), np.asarray(y, float)) for x, y in cells]
    if not cells or any(len(x) != len(y) or len(x) < 1 for x, y in cells):
        raise ValueError("every cell needs the same seeds on both arms")
    diffs = [np.zeros(len(x)) if (s := _scale(x, y)) == 0 else (x - y) / s for x, y in cells]
    obs = abs(float(np.mean([d.mean() for d in diffs])))
    tol = 1e-9 * (1.0 + obs)
    n = sum(len(d) for d in diffs)
    weights = np.concatenate([d / len(d) for d in diffs]) / len(cells)  # T = weights @ signs
    if 2**n <= max_exact:
        signs = np.array(list(itertools.product((1.0, -1.0), repeat=n)))
        return float(np.mean(np.abs(signs @ weights) >= obs - tol)), True
    signs = np.random.default_rng(seed).choice((1.0, -1.0), size=(draws, n))
    count = int(np.sum(np.abs(signs @ weights) >= obs - tol))
    return (count + 1) / (draws + 1), False


def van_elteren(cells: Sequence[Cell]) -> tuple[float, float]:
    """Van Elteren's stratified rank-sum test: (z, two-sided p). Each cell's rank sum of X among
    its N_c runs (ties get the mean rank), weighted by 1 / (N_c + 1); the variance corrected for
    ties. One cell: the Mann-Whitney test's normal approximation without continuity correction."""
    stat = mean = var = 0.0
    for x, y in cells:
        x, y = np.asarray(x, float), np.asarray(y, float)
        nx, ny = len(x), len(y)
        n = nx + ny
        ranks = stats.rankdata(np.concatenate([x, y]))
        _, t = np.unique(ranks, return_counts=True)
        ties = float(np.sum(t**3 - t)) / (n * (n - 1)) if n > 1 else 0.0
        w = 1.0 / (n + 1)
        stat += w * ranks[:nx].sum()
        mean += w * nx * (n + 1) / 2
        var += w**2 * nx * ny / 12 * ((n + 1) - ties)
    if var == 0:
        return 0.0, 1.0
    z = (stat - mean) / math.sqrt(var)
    return float(z), float(2 * stats.norm.sf(abs(z)))


@dataclass(frozen=True)
class Result:
    cells: int
    estimate: float
    ci_low: float
    ci_high: float
    p: float
    exact: bool
    z_rank: float
    p_rank: float
    p_paired: float | None  # None where the arms' seeds do not pair


def test(cells: Sequence[Cell], draws: int = DRAWS, seed: int = 0, reps: int = BOOT,
         paired: bool = False) -> Result:
    """The pooled test over the cells, its estimate and interval, van Elteren's check and, with
    `paired` (each cell's arms in the same seed order), the sign-flip check."""
    p, exact = pooled_p(cells, draws, seed)
    lo, hi = interval(cells, reps, seed)
    z, pr = van_elteren(cells)
    pp = paired_p(cells, draws, seed)[0] if paired else None
    return Result(len(cells), statistic(cells), lo, hi, p, exact, z, pr, pp)


def family_p(groups: Sequence[Sequence[Cell]], draws: int = DRAWS, seed: int = 0) -> np.ndarray:
    """Holm-adjusted pooled p of each group of cells (one secondary family)."""
    return holm(np.array([pooled_p(g, draws, seed)[0] for g in groups]))
