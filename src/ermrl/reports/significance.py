"""The tests behind the verdicts: the two-sided permutation test of a difference of means over
seeds (exact over every split up to MAX_EXACT, else DRAWS random splits with a fixed seed),
Holm's step-down adjustment, Welch's interval, and the seeds a side that 80% power would need.
Pure numpy/scipy, each checked against hand-worked cases in tests/unit/test_verdicts.py.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy import stats

MAX_EXACT = 20_000
DRAWS = 20_000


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


def reachable_seeds(level: float) -> int | None:
    """The fewest seeds a side at which a complete separation gives a permutation p below
    level: fewer can never be called ahead or behind, whatever the effect. None where no count
    can (a level at or below 1 / (DRAWS + 1), the floor of the random-split p)."""
    for n in range(2, 64):
        if smallest_p(n, n) < level:
            return n
    return None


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
