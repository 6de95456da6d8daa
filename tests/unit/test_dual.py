"""Spec 11, items 1-4: the key-fraction schedule, batch composition, provenance, reproducibility."""

import math

import numpy as np
import pytest

from ermrl.core.config import ERMConfig
from ermrl.replay import DualReplay, Storage, Transition, key_count, key_fraction, linear, uniform

T = 1_000_000
CFG = ERMConfig()


def rho(t):
    return key_fraction(CFG, t / T)


def test_schedule_values_and_crossover():
    assert rho(0) == 0.0
    assert rho(4000) == pytest.approx(0.2, abs=1e-15)
    assert rho(7968) == pytest.approx(50 * 7968 / T, abs=1e-15)  # K_t binds
    assert rho(7969) == pytest.approx(0.4 - 0.2 * 7969 / T, abs=1e-15)  # Prt_t binds
    assert rho(T) == pytest.approx(0.2, abs=1e-15)
    cross = 0.4 * T / 50.2
    assert 7968 < cross < 7969
    for t in (10_000, 250_000, 999_999):
        assert rho(t) == min(0.4 - 0.2 * t / T, 50 * t / T)


def fill(n_key, n_non):
    key, non = Storage(1000, 1, 1), Storage(1000, 1, 1)
    for i in range(n_key):
        key.add(Transition(np.zeros(1), np.zeros(1), 1.0 + i, np.zeros(1), False))  # key rewards > 0
    for i in range(n_non):
        non.add(Transition(np.zeros(1), np.zeros(1), -1.0 - i, np.zeros(1), False))  # rewards < 0
    return DualReplay(key, non, linear, CFG)


@pytest.mark.parametrize("n_key", [0, 1, 5, 39, 500])
@pytest.mark.parametrize("t", [0, 3000, 7968, 10_000, 500_000, T])
def test_batch_composition_and_provenance(n_key, t):
    replay = fill(n_key, 300)
    batch, _, mask = replay.sample(100, np.random.default_rng(t + n_key), t / T)
    want = min(math.floor(rho(t) * 100 + 0.5), n_key)
    assert mask.sum() == want and len(mask) == 100
    assert mask.sum() <= n_key
    # every row came from the buffer its mask says, and from a filled slot
    np.testing.assert_array_equal(batch.reward > 0, mask)
    assert np.all(batch.reward[mask] <= n_key) and np.all(batch.reward[~mask] >= -300)


def test_empty_key_buffer_gives_no_key_rows_and_min_key_size_applies():
    assert key_count(CFG, 0.5, 100, 0, 50) == 0
    cfg = ERMConfig(min_key_size=10)
    assert key_count(cfg, 0.5, 100, 9, 50) == 0
    assert key_count(cfg, 0.5, 100, 10, 50) == 10


def test_only_key_transitions_fill_the_whole_batch():
    replay = fill(20, 0)
    batch, _, mask = replay.sample(100, np.random.default_rng(0), 0.5)
    assert mask.all() and np.all(batch.reward > 0)


def test_count_mode_matches_its_formula():
    cfg = ERMConfig(schedule_mode="count")
    for x in (0.0, 0.1, 4 / 7, 0.9, 1.0):
        want = min(math.floor((0.4 - 0.2 * x) * 100 + 0.5), math.floor(50 * x))
        assert key_count(cfg, x, 100, 10_000, 10_000) == want
    assert key_count(cfg, 0.0, 100, 10_000, 10_000) == 0
    peak = max(key_count(cfg, x, 100, 10_000, 10_000) for x in np.linspace(0, 1, 1001))
    assert peak == 28
    assert key_count(cfg, 1.0, 100, 10_000, 10_000) == 20


def test_rounding_is_half_up():
    cfg = ERMConfig(prt_start=0.305, prt_end=0.305, k_t_coef=1e9)
    assert key_count(cfg, 0.5, 100, 1000, 1000) == 31  # 30.5 (+ float error) -> 31
    cfg = ERMConfig(prt_start=0.125, prt_end=0.125, k_t_coef=1e9)
    assert key_count(cfg, 0.5, 4, 1000, 1000) == 1  # 0.5 -> 1


def test_same_seed_same_batches():
    a = fill(100, 300).sample(100, np.random.default_rng(9), 0.3)
    b = fill(100, 300).sample(100, np.random.default_rng(9), 0.3)
    for x, y in zip(a[0], b[0]):
        np.testing.assert_array_equal(x, y)


def test_uniform_within_buffer_option():
    key, non = Storage(100, 1, 1), Storage(100, 1, 1)
    for i in range(100):
        non.add(Transition(np.zeros(1), np.zeros(1), float(i), np.zeros(1), False))
    batch, _, _ = DualReplay(key, non, uniform, CFG).sample(100_000, np.random.default_rng(0), 0.5)
    counts = np.bincount(batch.reward.astype(int), minlength=100)
    assert counts.min() > 800 and counts.max() < 1200


def test_each_buffer_samples_with_a_sampler_of_its_own():
    """ERM with PER inside each buffer: a row's index names its buffer, its TD error reaches that
    buffer's sum tree, and a high-priority row of each buffer is drawn more than its share."""
    from ermrl.core.config import ERMConfig
    from ermrl.replay import ReplaySettings, erm_replay

    r = erm_replay(1, 1, ReplaySettings(erm=ERMConfig(within_buffer="per", key_capacity=10,
                                                      non_capacity=20)))
    assert isinstance(r, DualReplay) and r.prioritized
    for i in range(30):
        r.add(Transition(np.array([i], np.float32), np.zeros(1, np.float32), 0.0,
                         np.zeros(1, np.float32), False, key=i < 10))
    rng = np.random.default_rng(0)
    s = r.sample(100, rng, 0.5)
    assert s.batch.weight is not None and s.batch.weight.shape == (100,)
    assert (s.slots[s.from_key] < 10).all() and (s.slots[~s.from_key] >= 10).all()
    r.update_priorities(np.array([3, 10 + 7]), np.array([50.0, 50.0]))  # key slot 3, non slot 7
    draws = [r.sample(100, rng, 0.5) for _ in range(200)]
    key = np.concatenate([d.batch.obs[d.from_key, 0] for d in draws])
    non = np.concatenate([d.batch.obs[~d.from_key, 0] for d in draws])
    # leaves (50 + 1e-6)^0.6 = 10.46 against 1 for the others: 10.46 / 19.46 = 0.54 of the key
    # rows (uniform: 0.1), 10.46 / 29.46 = 0.36 of the non-key rows (uniform: 0.05)
    assert abs(np.mean(key == 3) - 0.537) < 0.05 and abs(np.mean(non == 17) - 0.355) < 0.03
    restored = erm_replay(1, 1, ReplaySettings(erm=ERMConfig(within_buffer="per", key_capacity=10,
                                                             non_capacity=20)))
    restored.restore(r.state())
    a = r.sample(64, np.random.default_rng(1), 0.5)
    b = restored.sample(64, np.random.default_rng(1), 0.5)
    np.testing.assert_array_equal(a.slots, b.slots)
    np.testing.assert_array_equal(a.batch.weight, b.batch.weight)
