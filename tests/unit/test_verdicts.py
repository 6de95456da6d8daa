"""The verdicts' statistics against hand-worked cases, and their error rates by simulation: under
the null a family of comparisons calls anything ahead or behind at most alpha (+ simulation
noise) of the time, and a planted effect is found."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from ermrl.reports import significance, verdicts
from ermrl.studies.analysis import Analysis


def test_permutation_p_by_hand():
    # 20 splits of 6 runs into 3 + 3; only the observed split and its mirror are as extreme
    assert significance.permutation_p([1, 2, 3], [4, 5, 6])[0] == pytest.approx(2 / 20)
    # pooled 0,0,1,1,2,2: |diff| >= 4/3 when X sums to <= 1 ({0,0,1} twice) or >= 5 ({1,2,2} twice)
    assert significance.permutation_p([0, 0, 1], [1, 2, 2])[0] == pytest.approx(4 / 20)
    assert significance.permutation_p([3, 1, 2], [2, 1, 3])[0] == pytest.approx(1.0)
    # 2 + 3 = 10 splits: for {4, 5} against {1, 2, 3} (2.5) the split {1, 2} is as far the other
    # way (-2.5); for {10, 11} against {1, 2, 3} (8.5) no other split is (the next, {1, 2}: -6.5)
    assert significance.permutation_p([4, 5], [1, 2, 3])[0] == pytest.approx(2 / 10)
    assert significance.permutation_p([10, 11], [1, 2, 3])[0] == pytest.approx(1 / 10)
    assert significance.smallest_p(5, 5) == pytest.approx(2 / 252)
    assert significance.smallest_p(2, 3) == pytest.approx(1 / 10)
    assert significance.smallest_p(15, 15) == pytest.approx(1 / 20_001)


def test_random_splits_agree_with_every_split():
    rng = np.random.default_rng(3)
    x, y = rng.normal(0.8, 1, 8), rng.normal(0, 1, 8)  # C(16, 8) = 12,870 splits
    exact = significance.permutation_p(x, y)[0]
    _, is_exact = significance.split_masks(8, 8)
    assert is_exact
    sampled = significance.permutation_p(x, y, max_exact=100)[0]  # 20,000 random splits
    assert sampled == significance.permutation_p(x, y, max_exact=100)[0]  # a fixed seed
    assert abs(sampled - exact) < 0.01 and 0.001 < exact < 0.99
    _, is_exact = significance.split_masks(15, 15)
    assert not is_exact


def test_holm_by_hand():
    # sorted 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 -> max(0.06, 0.04)
    np.testing.assert_allclose(significance.holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(significance.holm([0.5, 0.9]), [1.0, 1.0])
    np.testing.assert_allclose(significance.holm([0.02]), [0.02])


def test_welch_interval_and_power_seeds():
    rng = np.random.default_rng(1)
    x, y = rng.normal(1, 1, 7), rng.normal(0, 2, 5)
    d, lo, hi = significance.welch(x, y)
    ci = stats.ttest_ind(x, y, equal_var=False).confidence_interval(0.95)
    assert d == pytest.approx(x.mean() - y.mean())
    assert (lo, hi) == pytest.approx((ci.low, ci.high))
    # difference 1, variances 1 + 1 at 0.05 and 80%: (1.96 + 0.84)^2 * 2 = 15.7 -> 16
    a, b = np.array([1.0, 0.0, 2.0]), np.array([0.0, -1.0, 1.0])
    assert significance.seeds_for_power(a, b, 0.05) == math.ceil(
        (stats.norm.ppf(0.975) + stats.norm.ppf(0.8)) ** 2 * 2 / 1)
    assert significance.seeds_for_power(a, a, 0.05) is None
    # 2/252 < 0.01 at five a side, 2/70 > 0.01 at four; 2/20 > 0.05 > 2/70
    assert significance.reachable_seeds(0.01) == 5 and significance.reachable_seeds(0.05) == 4


@pytest.mark.parametrize("n", [5, 10])
def test_null_family_wise_rate(n):
    """Identical arms, a family of 8 comparisons, 2,000 draws: any `ahead` or `behind` in at most
    alpha + 0.02 of the families (at 5 seeds no verdict is reachable: 8 x 2/252 > 0.05)."""
    rng = np.random.default_rng(20261218 + n)
    x, y = rng.standard_normal((2000, 8, n)), rng.standard_normal((2000, 8, n))
    p = significance.permutation_p(x, y)
    rate = np.mean([(significance.holm(row) < 0.05).any() for row in p])
    assert rate <= 0.05 + 0.02


def test_a_planted_effect_is_found():
    """2 standard deviations at 10 seeds a side: found in at least 90% of draws as the one
    planned comparison, and (Holm's first step then needs 0.05 / 8) in at least 85% as one of
    a family of 8 whose other seven are null (measured with this seed: 0.991 alone, 0.90 in the
    family; the null rates of the test above: 0.000 at 5 seeds, 0.051 at 10)."""
    rng = np.random.default_rng(7)
    x, y = rng.standard_normal((2000, 8, 10)), rng.standard_normal((2000, 8, 10))
    x[:, 0] += 2.0
    p = significance.permutation_p(x, y)
    assert np.mean(p[:, 0] < 0.05) >= 0.90
    assert np.mean([significance.holm(row)[0] < 0.05 for row in p]) >= 0.85


def _runs(arms: dict[str, list[float]], algo="td3", env="E-v0"):
    sc, ev = [], []
    for v, vals in arms.items():
        for s, val in enumerate(vals):
            name = f"{algo}-{v}-{env}-s{s}"
            sc.append(dict(name=name, algo=algo, variant=v, env=env, seed=s))
            ev += [dict(step=t, mean_return=val + (100.0 if t == 4 else 0.0), name=name)
                   for t in range(5)]
    return pd.DataFrame(sc), pd.DataFrame(ev)


def test_family_metric_stages_and_verdicts():
    sc, ev = _runs({"base": [0, 1, 2, 3, 4, 5, 6, 7, 8, 9], "erm": [20, 21, 22, 23, 24, 2, 1, 0, 3, 4]})
    # last:2 is each run's value + 50 (the last evaluation adds 100): differences as planned
    plan = Analysis("last:2", (("erm", "base"),), 0.05, (5, 10), (0.01, 0.045), "before")
    fam = verdicts.family(sc, ev, plan)
    r = fam.rows.iloc[0]
    assert (r.stage, r.n_x, r.verdict) == (1, 5, "ahead")  # complete separation at stage 1: 2/252
    assert r.p == pytest.approx(2 / 252) and r.mean_x == pytest.approx(72)
    fam = verdicts.family(*_runs({"base": [0, 1, 2, 3], "erm": [9, 9, 9, 9]}), plan)
    assert fam.rows.iloc[0].verdict.startswith("no verdict: stage 1 needs 5 seeds a side, 4 done")
    # defaults: every variant against base; final = value + 100 for both, so no difference
    fam = verdicts.family(*_runs({"base": [0, 1, 2], "erm": [0, 1, 2], "lin": [1, 2, 3]}),
                          Analysis())
    assert list(fam.rows.x) == ["erm", "lin"] and set(fam.rows.verdict) == {"not distinguishable"}
    assert "not declared in advance" in fam.notes[0]
    assert any("no comparison can be called ahead or behind" in n for n in fam.notes)
    shown = verdicts.shown(fam, lambda a, v: f"{a}+{v}")
    assert list(shown) == ["E-v0"] and shown["E-v0"].index[0] == "td3+erm > td3+base"


def test_unequal_arms_interim_runs_and_a_family_that_never_shrinks():
    sc, ev = _runs({"base": [0, 1, 2, 3, 4, 5, 6, 7], "erm": [9, 10, 11]})
    fam = verdicts.family(sc, ev, Analysis("final", (("erm", "base"),)))
    r = fam.rows.iloc[0]
    assert (r.n_x, r.n_y) == (3, 8)  # every finished seed of each arm, none cut
    assert r.p == pytest.approx(1 / math.comb(11, 3))  # {9,10,11} on top is the one extreme split
    planned = {("td3", "E-v0", "base"): tuple(range(8)), ("td3", "E-v0", "erm"): tuple(range(5))}
    fam = verdicts.family(sc, ev, Analysis("final", (("erm", "base"),)), planned=planned)
    assert fam.rows.iloc[0].verdict == "interim: 3/5 and 8/8 planned seeds"
    # stages: three planned comparisons, only one reaches stage 2; Holm still counts three
    sc, ev = _runs({"base": list(range(10)), "a": [v + 30 for v in range(10)],
                    "b": [0, 1, 2, 3, 4], "c": [5, 6, 7, 8, 9]})
    plan = Analysis("final", (("a", "base"), ("b", "base"), ("c", "base")), 0.05, (5, 10),
                    (0.01, 0.045))
    rows = verdicts.family(sc, ev, plan).rows.set_index("x")
    # 3 x 2/252 = 0.024 >= 0.01 at stage 1; at stage 2 its p is ~1e-4 (20,000 random splits)
    assert rows.loc["a", "stage"] == 2 and rows.loc["a", "verdict"] == "ahead"
    assert rows.loc["a", "p_holm"] == pytest.approx(min(1, 3 * rows.loc["a", "p"]))
    # b and c have five seeds: judged at stage 1 only, and not decided there
    assert list(rows.loc[["b", "c"], "stage"]) == [1, 1]
    assert set(rows.loc[["b", "c"], "verdict"]) == {
        "not distinguishable at stage 1 of 2; the plan's next look: 10 seeds a side at alpha 0.045"}
    # at the last stage an undecided comparison is plainly not distinguishable
    sc, ev = _runs({"base": list(range(10)), "erm": [v + 0.5 for v in range(10)]})
    plan = Analysis("final", (("erm", "base"),), 0.05, (5, 10), (0.01, 0.045))
    r = verdicts.family(sc, ev, plan).rows.iloc[0]
    assert (r.stage, r.verdict) == (2, "not distinguishable")


def test_a_stage_is_judged_on_its_planned_seeds_only():
    """Stage 1 is each arm's five smallest planned seeds: a later seed that finished first never
    stands in for a missing one, and seeds beyond the stage do not enter it."""
    plan = Analysis("final", (("erm", "base"),), 0.05, (5, 10), (0.01, 0.045), "before")
    planned = {("td3", "E-v0", v): tuple(range(10)) for v in ("base", "erm")}
    sc, ev = _runs({"base": [0, 1, 2, 3, 4], "erm": [10, 11, 12, 13, 14, 15]})
    sc, ev = sc[sc.name != "td3-erm-E-v0-s4"], ev[ev.name != "td3-erm-E-v0-s4"]
    r = verdicts.family(sc, ev, plan, planned=planned).rows.iloc[0]
    # erm has five finished seeds (0-3 and 5), but stage 1 is seeds 0-4 and erm's seed 4 is missing
    assert r.verdict == "no verdict: stage 1 needs seeds 0, 1, 2, 3, 4 of each arm; not done: erm seed 4"
    # without the plan, each arm's finished seeds stand for it: 0-3 and 5 then make stage 1
    assert verdicts.family(sc, ev, plan).rows.iloc[0].verdict == "ahead"
    # seven seeds a side done: stage 1 uses seeds 0-4 only, and stage 2 waits for all ten
    sc, ev = _runs({"base": [0, 1, 2, 3, 4, 50, 50], "erm": [10, 11, 12, 13, 14, -50, -50]})
    r = verdicts.family(sc, ev, plan, planned=planned).rows.iloc[0]
    assert (r.stage, r.n_x, r.n_y, r.verdict) == (1, 5, 5, "ahead")
    assert r.mean_x - r.mean_y == pytest.approx(10)
    assert r.p == pytest.approx(2 / 252)
    # stage 2: seeds 0-8 and 10 finished on erm, planned 0-9; seed 10 must not stand in for 9.
    # Stage 1 cannot decide (2 comparisons: 2 x 2/252 >= 0.01); seeds 0-9 would be 'ahead'.
    two = Analysis("final", (("erm", "base"), ("lin", "base")), 0.05, (5, 10), (0.01, 0.045))
    planned = {("td3", "E-v0", v): tuple(range(10)) for v in ("base", "erm", "lin")}
    sc, ev = _runs({"base": list(range(11)), "erm": [v + 30 for v in range(11)],
                    "lin": list(range(11))})
    sc, ev = sc[sc.name != "td3-erm-E-v0-s9"], ev[ev.name != "td3-erm-E-v0-s9"]
    rows = verdicts.family(sc, ev, two, planned=planned).rows.set_index("x")
    assert rows.loc["erm", "stage"] == 1 and rows.loc["erm", "verdict"].startswith(
        "not distinguishable at stage 1 of 2")
    # with its seed 9 done, erm is 'ahead' at stage 2: the missing seed is what held it back
    sc2, ev2 = _runs({"base": list(range(10)), "erm": [v + 30 for v in range(10)],
                      "lin": list(range(10))})
    assert verdicts.family(sc2, ev2, two, planned=planned).rows.set_index("x").loc[
        "erm", "verdict"] == "ahead"
    # arms with different planned seeds: the message says so rather than listing one arm's
    planned = {("td3", "E-v0", "base"): tuple(range(10)), ("td3", "E-v0", "erm"): (1, 2, 3, 4, 6)}
    sc, ev = _runs({"base": [0, 1, 2, 3, 4], "erm": [9, 9, 9, 9, 9]})
    r = verdicts.family(sc, ev, plan, planned=planned).rows.iloc[0]
    assert r.verdict == ("no verdict: stage 1 needs each arm's 5 smallest planned seeds; "
                         "not done: erm seed 6")


def test_against_pairs_are_a_family_of_their_own():
    sc, ev = _runs({"base": [0, 1, 2, 3, 4], "erm": [10, 11, 12, 13, 14], "lin": [5, 6, 7, 8, 9]})
    plan = Analysis("final", (("erm", "base"),), declared="before")
    alone = verdicts.family(sc, ev, plan).rows
    both = verdicts.family(sc, ev, plan, extra=[("lin", "erm"), ("base", "erm")]).rows
    assert list(both.family) == ["planned", "--against"]  # base > erm is erm > base: dropped
    assert both.iloc[0].p_holm == alone.iloc[0].p_holm == pytest.approx(2 / 252)
    assert significance.reachable_seeds(0.01 / 201) is None  # below the random-split floor: no hang


def test_kruskal_wallis_is_per_algorithm():
    sc1, ev1 = _runs({"base": [0, 1, 2], "erm": [1, 2, 3], "lin": [2, 3, 4]}, algo="td3")
    sc2, ev2 = _runs({"base": [50, 51, 52], "erm": [51, 52, 53]}, algo="sac")
    fam = verdicts.family(pd.concat([sc1, sc2]), pd.concat([ev1, ev2]), Analysis())
    kw = [n for n in fam.notes if "Kruskal" in n]
    assert len(kw) == 1 and "TD3: Kruskal-Wallis over its 3 arms" in kw[0]
    assert "interim" not in kw[0]
    planned = {("td3", "E-v0", v): tuple(range(5)) for v in ("base", "erm", "lin")}
    kw = [n for n in verdicts.family(sc1, ev1, Analysis(), planned=planned).notes
          if "Kruskal" in n]
    assert kw[0].endswith("(names no pair; interim, as the planned seeds are not all done).")


def test_the_note_names_the_plan_before_a_planned_comparison_has_both_arms():
    sc, ev = _runs({"base": [0, 1, 2]})
    plan = Analysis("last:5", (("erm", "base"),), declared="before")
    fam = verdicts.family(sc, ev, plan)
    assert fam.rows.empty
    assert "planned, in each algorithm and env: erm > base; 0 comparisons (a pair in an " \
        "algorithm and env) with finished runs on both arms" in fam.notes[0]
    one = verdicts.family(*_runs({"base": [0, 1], "erm": [2, 3]}), plan).notes[0]
    assert "; 1 comparison (a pair in an algorithm and env) with finished runs" in one
    assert fam.notes[1] == "No planned comparison has finished runs on both of its arms."
