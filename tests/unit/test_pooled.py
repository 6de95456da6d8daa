"""The pooled test (reports/pooled.py): hand-worked cases, its invariances, van Elteren against
scipy's Mann-Whitney on one cell, a null simulation of the Table 1 design (twelve cells, five
seeds a side) whose rate of any verdict stays within alpha + 0.02, and a planted effect of one
standard deviation in every cell found in at least 95% of designs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy import stats

from ermrl.reports import pooled
from ermrl.reports.significance import holm


def test_statistic_by_hand():
    # cell 1: runs 1, 2 | 3, 4: all four have sd sqrt(5/3); difference -2
    # cell 2: runs 0, 0 | 0, 2: sd 1; difference -1
    cells = [(np.array([1.0, 2.0]), np.array([3.0, 4.0])), (np.zeros(2), np.array([0.0, 2.0]))]
    assert pooled.statistic(cells) == pytest.approx((-2 / np.sqrt(5 / 3) - 1) / 2)


def test_exact_p_by_hand():
    # One cell, 2 a side, runs 1, 2, 3, 4: the six splits give differences -2, -1, 0, 0, 1, 2
    # (X = {1,2}, {1,3}, {1,4}, {2,3}, {2,4}, {3,4}); |diff| >= 2 in two of them.
    p, exact = pooled.pooled_p([(np.array([1.0, 2.0]), np.array([3.0, 4.0]))])
    assert exact and p == pytest.approx(2 / 6)
    # Two such cells, one reversed: the observed T is 0, so every relabelling is as extreme.
    cells = [(np.array([1.0, 2.0]), np.array([3.0, 4.0])), (np.array([3.0, 4.0]),
                                                            np.array([1.0, 2.0]))]
    assert pooled.pooled_p(cells) == (1.0, True)
    # Two alike cells: T = -2/s; of the 36 combinations, |T| >= that only where both are at the
    # extreme on the same side: 2 of 36.
    same = [(np.array([1.0, 2.0]), np.array([3.0, 4.0]))] * 2
    assert pooled.pooled_p(same)[0] == pytest.approx(2 / 36)


def test_exact_against_brute_force():
    rng = np.random.default_rng(3)
    cells = [(rng.normal(size=3), rng.normal(size=2)), (rng.normal(size=2), rng.normal(size=3))]
    obs = abs(pooled.statistic(cells))
    count = total = 0
    for a in itertools.combinations(range(5), 3):
        for b in itertools.combinations(range(5), 2):
            perm = []
            for (x, y), idx in zip(cells, (a, b)):
                runs = np.concatenate([x, y])
                mask = np.isin(np.arange(5), idx)
                perm.append((runs[mask], runs[~mask]))
            count += abs(pooled.statistic(perm)) >= obs - 1e-12
            total += 1
    assert pooled.pooled_p(cells) == (pytest.approx(count / total), True)


def test_random_draws_agree_with_exact():
    rng = np.random.default_rng(0)
    cells = [(rng.normal(0.5, 1, 3), rng.normal(0, 1, 3)) for _ in range(3)]  # 20**3 = 8000
    exact, is_exact = pooled.pooled_p(cells)
    drawn, is_drawn = pooled.pooled_p(cells, draws=20_000, max_exact=100)
    assert is_exact and not is_drawn
    assert abs(exact - drawn) < 0.01  # 20,000 draws: sd of the estimate < 0.0036


def test_units_and_labels_do_not_matter():
    rng = np.random.default_rng(1)
    cells = [(rng.normal(0.3, 1, 5), rng.normal(0, 1, 5)) for _ in range(4)]
    p = pooled.pooled_p(cells)[0]
    assert 0.01 < p < 0.9
    rescaled = [(100 * x + 7, 100 * y + 7) if i % 2 else (x, y) for i, (x, y) in enumerate(cells)]
    assert pooled.pooled_p(rescaled)[0] == pytest.approx(p)
    swapped = [(y, x) for x, y in cells]  # two-sided: X and Y exchanged, the same p but for
    assert pooled.pooled_p(swapped)[0] == pytest.approx(p, abs=0.01)  # the draws' noise
    assert pooled.statistic(swapped) == pytest.approx(-pooled.statistic(cells))


def test_a_constant_cell_adds_nothing():
    rng = np.random.default_rng(2)
    cells = [(rng.normal(1, 1, 4), rng.normal(0, 1, 4))]
    flat = [*cells, (np.ones(4), np.ones(4))]
    assert pooled.statistic(flat) == pytest.approx(pooled.statistic(cells) / 2)
    assert pooled.pooled_p(flat)[0] == pytest.approx(pooled.pooled_p(cells)[0])


def test_van_elteren_on_one_cell_is_mann_whitney():
    rng = np.random.default_rng(4)
    x, y = rng.normal(0.8, 1, 5), rng.normal(0, 1, 5)
    _, p = pooled.van_elteren([(x, y)])
    ref = stats.mannwhitneyu(x, y, alternative="two-sided", method="asymptotic",
                             use_continuity=False)
    assert p == pytest.approx(ref.pvalue)
    ties = (np.array([1.0, 1.0, 2.0]), np.array([1.0, 3.0, 3.0]))
    ref = stats.mannwhitneyu(*ties, method="asymptotic", use_continuity=False)
    assert pooled.van_elteren([ties])[1] == pytest.approx(ref.pvalue)


def test_van_elteren_by_hand():
    # Two cells of 2 a side, X above Y in both: rank sums 7, each weighted 1/5; the mean of
    # each 2 * 5 / 2 / 5 = 1; the variance of each (1/25) * 4 / 12 * 5 = 1/15:
    # z = (2 * 7/5 - 2) / sqrt(2 / 15).
    cells = [(np.array([3.0, 4.0]), np.array([1.0, 2.0]))] * 2
    z, p = pooled.van_elteren(cells)
    assert z == pytest.approx(0.8 / np.sqrt(2 / 15))
    assert p == pytest.approx(2 * stats.norm.sf(z))


def test_paired_sign_flips_by_hand():
    # One cell, two seeds: runs (3, 1) and (2, 0), all four of sd sqrt(5/3): pair differences
    # 1 and 2 over s; the four sign combinations give |T| = 1.5, 0.5, 0.5, 1.5 (over s): 2 of 4
    # are as extreme as the observed 1.5.
    p, exact = pooled.paired_p([(np.array([1.0, 2.0]), np.array([0.0, 0.0]))])
    assert exact and p == pytest.approx(2 / 4)
    cells = [(np.array([3.0, 2.0]), np.array([1.0, 0.0]))] * 2  # equal differences: 2 of 16
    assert pooled.paired_p(cells)[0] == pytest.approx(2 / 16)
    rng = np.random.default_rng(6)
    cells = [(rng.normal(0.5, 1, 5), rng.normal(0, 1, 5)) for _ in range(4)]  # 2**20 signs
    exact_p = pooled.paired_p(cells, max_exact=2**20)[0]
    assert abs(pooled.paired_p(cells)[0] - exact_p) < 0.01
    with pytest.raises(ValueError, match="same seeds"):
        pooled.paired_p([(np.ones(3), np.ones(2))])


def test_interval_brackets_the_estimate_and_moves_with_it():
    rng = np.random.default_rng(5)
    cells = [(rng.normal(1, 1, 5), rng.normal(0, 1, 5)) for _ in range(12)]
    lo, hi = pooled.interval(cells)
    t = pooled.statistic(cells)
    assert lo < t < hi and lo > 0  # an effect of 1 sd in every cell: the interval excludes 0


def _designs(n: int, effect: float, seed: int) -> list[list[pooled.Cell]]:
    """n designs of twelve cells, five seeds a side, each cell on a scale of its own (returns
    from 1 to 10,000), Y ~ N(mu, sd), X ~ N(mu + effect * sd, sd)."""
    rng = np.random.default_rng(seed)
    mu = rng.uniform(0, 10_000, 12)
    sd = rng.uniform(1, 2_000, 12)
    return [[(rng.normal(m + effect * s, s, 5), rng.normal(m, s, 5)) for m, s in zip(mu, sd)]
            for _ in range(n)]


def _verdicts(cells: list[pooled.Cell], alpha: float = 0.05) -> tuple[bool, bool, bool]:
    """Whether the primary test, the family of three (by algorithm: cells 0-3, 4-7, 8-11) or the
    family of four (by task: every fourth cell) names any verdict."""
    primary = pooled.pooled_p(cells, draws=2000)[0] < alpha
    algos = holm(np.array([pooled.pooled_p(cells[i:i + 4], draws=2000)[0] for i in (0, 4, 8)]))
    tasks = holm(np.array([pooled.pooled_p(cells[i::4], draws=2000)[0] for i in range(4)]))
    return primary, bool((algos < alpha).any()), bool((tasks < alpha).any())


def test_null_designs_name_a_verdict_at_most_alpha_plus_two_points():
    hits = np.array([_verdicts(d) for d in _designs(1000, 0.0, seed=11)])
    rates = hits.mean(axis=0)
    assert (rates <= 0.07).all(), rates  # primary, by algorithm, by task
    assert rates[0] >= 0.02  # and the test is not so conservative that it never speaks


def test_an_effect_of_one_sd_in_every_cell_is_found():
    found = [pooled.pooled_p(d, draws=2000)[0] < 0.05 and pooled.statistic(d) > 0
             for d in _designs(1000, 1.0, seed=12)]
    assert np.mean(found) >= 0.95


# -- the report's pooled family (pooled_verdicts.py) ---------------------------------------------
def _table(values: dict[tuple[str, str, str], list[float]]):
    """Runs and evaluations whose last:2 metric is each given value (the last evaluation + 0)."""
    import pandas as pd

    sc, ev = [], []
    for (algo, env, v), vals in values.items():
        for s, val in enumerate(vals):
            name = f"{algo}-{v}-{env}-s{s}"
            sc.append(dict(name=name, algo=algo, variant=v, env=env, seed=s))
            ev += [dict(step=t, mean_return=val, name=name) for t in range(3)]
    return pd.DataFrame(sc), pd.DataFrame(ev)


def _plan(**kw):
    from ermrl.studies.analysis import Analysis, Pooled

    return Analysis("last:2", (("erm", "base"),), declared="before",
                    pooled=Pooled(("erm", "base"), 0.05, **kw))


def test_the_report_waits_for_every_planned_run():
    from ermrl.reports import pooled_verdicts

    values = {(a, e, v): [1.0, 2.0, 3.0] if v == "base" else [4.0, 5.0, 6.0]
              for a in ("td3", "sac") for e in ("A-v0", "B-v0") for v in ("base", "erm")}
    sc, ev = _table(values)
    planned = {k: (0, 1, 2) for k in values}
    planned[("sac", "B-v0", "erm")] = (0, 1, 2, 3)  # one run not finished
    t = pooled_verdicts.pooled_family(sc, ev, _plan(by=("algo",)), planned)
    assert t.rows.empty and "24 of 25 are" in t.notes[1] and "no pooled p" in t.notes[1]
    planned[("sac", "B-v0", "erm")] = (0, 1, 2)
    t = pooled_verdicts.pooled_family(sc, ev, _plan(by=("algo", "env"),
                                                    without=(("td3", "A-v0"),)), planned)
    rows = t.rows.set_index("analysis")
    # every cell a complete separation in erm's favour; 20**4 = 160,000 relabellings, more than
    # the exact limit, so drawn: only the two extreme combinations (1 in 80,000) are as extreme
    assert rows.loc["all cells", "cells"] == 4 and rows.loc["all cells", "verdict"].startswith(
        "erm ahead of base on average")
    assert rows.loc["all cells", "p"] < 0.001
    assert list(rows.index) == ["all cells", "SAC", "TD3", "A-v0", "B-v0",
                                "without TD3 on A-v0"]
    # two cells of 3 a side: 400 relabellings, exact; p = 2/400 before Holm, 4/400 after
    assert rows.loc["SAC", "p"] == pytest.approx(2 / 400) and rows.loc["SAC", "exact"]
    assert rows.loc["SAC", "p_holm"] == pytest.approx(4 / 400)
    assert rows.loc["without TD3 on A-v0", "cells"] == 3
    assert "Van Elteren" in t.notes[1] and "Paired sign-flip test" in t.notes[2]
    shown = pooled_verdicts.shown(t)
    assert shown.loc["all cells", "p (Holm)"] == "–" and shown.loc["SAC", "p (Holm)"] == "0.0100"
    # gatekeeping: where the primary does not reject, no secondary row is read
    flat = {(a, e, v): [1.0, 5.0, 3.0] for a, e, v in values}
    t = pooled_verdicts.pooled_family(*_table(flat), _plan(by=("algo",)), planned)
    assert t.rows.verdict.iloc[0] == "not distinguishable"
    assert set(t.rows.verdict.iloc[1:]) == {"not read: the primary test is not distinguishable"}
    t = pooled_verdicts.pooled_family(sc, ev, _plan(), planned, manifest=False)
    assert t.rows.empty and "no sweep manifest" in t.notes[1]


def test_the_verdict_words():
    from ermrl.reports.pooled_verdicts import NOT, words

    assert words("erm", "base", 0.2, 0.05, 1.0) == NOT
    assert words("erm", "base", 0.01, 0.05, -0.3).startswith("erm behind base on average")
    assert "not a claim about any one cell" in words("erm", "base", 0.01, 0.05, 0.3)
