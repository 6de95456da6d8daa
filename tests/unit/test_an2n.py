"""Spec 11, items 5-8: similarity, dilemma selection, behaviour noise, SAC scaling."""

import numpy as np
import pytest

from ermrl.core.config import AN2NConfig, ERMConfig
from ermrl.explore import AN2N, KeyGate
from ermrl.explore.dilemma import DilemmaMemory, Episode, return_to_go, select_dilemma_states

D = 6


def memory_with(rows):
    m = DilemmaMemory(1000, D)
    m.add(np.asarray(rows))
    return m


def test_similarity_properties():
    rng = np.random.default_rng(0)
    rows = rng.standard_normal((50, D)) * 10
    m = memory_with(rows)
    for r in rows[:10]:
        assert m.similarity(r) == pytest.approx(1.0, abs=1e-6)
    s = rng.standard_normal(D)
    assert m.similarity(3.7 * s) == pytest.approx(m.similarity(s), abs=1e-6)
    single = memory_with(s[None])
    assert single.similarity(-s) == pytest.approx(-1.0, abs=1e-6)
    naive = max(float(np.dot(r, s) / np.linalg.norm(r) / np.linalg.norm(s)) for r in rows)
    assert m.similarity(s) == pytest.approx(naive, abs=1e-6)
    assert m.similarity(np.zeros(D)) == 0.0
    assert DilemmaMemory(10, D).similarity(s) == -np.inf


def test_memory_is_fifo_with_capacity():
    m = DilemmaMemory(250, D)
    rng = np.random.default_rng(1)
    rounds = [rng.standard_normal((100, D)) for _ in range(4)]
    for i, r in enumerate(rounds[:2]):
        m.add(r)
        assert len(m) == 100 * (i + 1)
    m.add(rounds[2])
    m.add(rounds[3])
    assert len(m) == 250
    assert m.similarity(rounds[0][0]) < 1 - 1e-3  # evicted (a random vector is never ~parallel)
    assert m.similarity(rounds[1][99]) == pytest.approx(1.0, abs=1e-6)  # kept: last 50 of round 1
    assert m.similarity(rounds[1][49]) < 1 - 1e-3


def episode(rewards, terminated=False, truncated=True, start=0):
    L = len(rewards)
    states = np.arange(start, start + L, dtype=np.float32)[:, None] * np.ones((1, D), np.float32)
    return Episode(states, np.zeros((L, 2), np.float32), np.asarray(rewards, np.float64),
                   terminated, truncated, np.full(D, start + L, np.float32))


def test_return_to_go_recursion_and_bootstrap():
    r = np.array([1.0, -2.0, 3.0, 0.5])
    g = return_to_go(r, 0.9, bootstrap=10.0)
    assert g[-1] == pytest.approx(0.5 + 0.9 * 10.0)
    for t in range(3):
        assert g[t] == pytest.approx(r[t] + 0.9 * g[t + 1])


def test_truncation_bootstraps_termination_does_not():
    value = lambda s: np.full(len(s), 100.0)
    trunc = episode([1.0, 1.0], terminated=False, truncated=True)
    term = episode([1.0, 1.0], terminated=True, truncated=False)
    from ermrl.explore.dilemma import score_episode

    np.testing.assert_allclose(score_episode(trunc, "return_to_go", 0.5, value, None),
                               [1 + 0.5 * (1 + 50), 1 + 50])
    np.testing.assert_allclose(score_episode(term, "return_to_go", 0.5, value, None), [1.5, 1.0])
    np.testing.assert_allclose(
        score_episode(trunc, "return_to_go_no_bootstrap", 0.5, value, None), [1.5, 1.0])


def test_selection_returns_exactly_the_k_lowest_with_stable_ties():
    rng = np.random.default_rng(2)
    eps = [episode(rng.normal(size=30), terminated=True, truncated=False, start=100 * i)
           for i in range(4)]
    chosen = select_dilemma_states(eps, 7, "return_to_go_no_bootstrap", 0.99)
    scores = np.concatenate([return_to_go(e.rewards, 0.99) for e in eps])
    states = np.concatenate([e.states for e in eps])
    np.testing.assert_array_equal(chosen, states[np.argsort(scores)[:7]])
    tied = [episode([0.0, 0.0, 0.0], True, False, 0), episode([0.0, 0.0, 0.0], True, False, 10)]
    np.testing.assert_array_equal(select_dilemma_states(tied, 4, "return_to_go", 0.9)[:, 0],
                                  [0, 1, 2, 10])
    per_ep = select_dilemma_states(eps, 3, "return_to_go", 0.99, pool="episode")
    assert len(per_ep) == 12
    worst = select_dilemma_states(eps, 30, "episode_return", 0.99)
    lowest = int(np.argmin([e.rewards.sum() for e in eps]))
    np.testing.assert_array_equal(worst, eps[lowest].states)


def an2n(stochastic=False, **kw):
    cfg = AN2NConfig(**{"gate": "threshold", **kw})
    x = AN2N(cfg, ERMConfig(), D, stochastic=stochastic, gamma=0.99)
    return x


def key_and_nonkey_states(x):
    s_key = np.ones(D)
    x.memory.add(s_key[None])
    s_non = -s_key
    return s_key, s_non


@pytest.mark.parametrize("combine,big_std", [("add", np.sqrt(0.05**2 + 0.4**2)),
                                             ("replace", 0.4)])
def test_deterministic_behaviour_noise(combine, big_std):
    x = an2n(noise_combine=combine)
    s_key, s_non = key_and_nonkey_states(x)
    rng = np.random.default_rng(3)
    zero, n = np.zeros(1), 20_000  # the std's relative standard error ~0.5%, MAD's ~0.8%
    # mu = 0 and a wide clip-free check: read the noise before clipping through its std
    non = np.array([x(s_non, zero, zero, rng, 0.5) for _ in range(n)], dtype=object)
    assert not any(k for _, k in non)
    a_non = np.array([a[0] for a, _ in non])
    assert a_non.std() == pytest.approx(0.05, rel=0.03)
    key = [x(s_key, zero, zero, rng, 0.5) for _ in range(n)]
    assert all(k for _, k in key)
    a_key = np.array([a[0] for a, _ in key])
    # clipping at +-1 is 2.5 sigma away: compare the std of the unclipped central part by MAD
    mad = np.median(np.abs(a_key)) / 0.6744897501960817
    assert mad == pytest.approx(big_std, rel=0.03)
    assert np.abs(a_key).max() <= 1.0


def test_actions_stay_in_bounds():
    x = an2n()
    s_key, _ = key_and_nonkey_states(x)
    rng = np.random.default_rng(4)
    acts = np.array([x(s_key, np.full(3, 0.95), np.zeros(3), rng, 0.5)[0] for _ in range(5000)])
    assert acts.max() <= 1.0 and acts.min() >= -1.0 and (acts == 1.0).any()


@pytest.mark.parametrize("target,expect", [("std", (1.5, 0.5)), ("variance", (1.5**0.5, 0.5**0.5))])
def test_sac_behaviour_scales_std_by_key_flag(target, expect):
    x = an2n(stochastic=True, sac_scale_target=target)
    s_key, s_non = key_and_nonkey_states(x)
    m, sigma = np.array([0.1, -0.2]), np.array([0.3, 0.7])
    for s, c in zip((s_key, s_non), expect):
        rng, ref = np.random.default_rng(5), np.random.default_rng(5)
        a, _ = x(s, m, sigma, rng, 0.5)
        xi = ref.standard_normal(2)
        np.testing.assert_allclose(np.arctanh(a) - m, c * sigma * xi, rtol=1e-6)


def test_empty_memory_never_flags():
    x = an2n()
    rng = np.random.default_rng(6)
    assert not any(x(rng.standard_normal(D), np.zeros(1), np.zeros(1), rng, 0.5)[1]
                   for _ in range(100))


def test_quantile_gate_flags_the_target_fraction():
    gate = KeyGate(AN2NConfig(gate="quantile", target_fraction=0.2, quantile_window=2000),
                   ERMConfig())
    rng = np.random.default_rng(7)
    flags = [gate(float(s), 0.5) for s in rng.random(20_000)]
    assert not any(flags[:100])
    assert np.mean(flags[2000:]) == pytest.approx(0.2, abs=0.02)
    # unset target fraction follows Prt_t = 0.4 - 0.2 t/T
    g2 = KeyGate(AN2NConfig(gate="quantile", target_fraction=None, quantile_window=2000),
                 ERMConfig())
    flags = [g2(float(s), 0.0) for s in rng.random(10_000)]
    assert np.mean(flags[2000:]) == pytest.approx(0.4, abs=0.03)
