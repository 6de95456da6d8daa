"""Spec 9.4: the linear sampler's law, checked exactly and statistically with fixed seeds."""

import itertools

import numpy as np
import pytest
from scipy import stats

from ermrl.replay import Storage, Transition, linear, uniform

M = 200_000


def age_ranks(sampler, n, m, seed):
    """Samplers return recency ranks (0 = newest); the spec's law is over age ranks (0 = oldest)."""
    return n - 1 - sampler(n, m, np.random.default_rng(seed))


def pmf(n):
    k = np.arange(n)
    return (2 * k + 1) / n**2


def chisquare_p(counts, expected):
    return stats.chisquare(counts, expected).pvalue


def test_exact_enumeration_of_the_min_of_two_uniforms():
    # min over pairs in recency space == max over pairs in age space: count must be 2k+1
    for n in (1, 2, 5, 20):
        counts = np.zeros(n, int)
        for i, j in itertools.product(range(n), repeat=2):
            counts[n - 1 - min(i, j)] += 1
        np.testing.assert_array_equal(counts, 2 * np.arange(n) + 1)


@pytest.mark.parametrize("n", [2, 7, 20])
def test_chi_square_fits_linear_and_rejects_alternatives(n):
    expected = M * pmf(n)
    k = age_ranks(linear, n, M, seed=n)
    assert chisquare_p(np.bincount(k, minlength=n), expected) > 1e-3
    # power: a uniform and a reversed (oldest-favouring) sampler must fail the same test
    u = age_ranks(uniform, n, M, seed=n + 1)
    assert chisquare_p(np.bincount(u, minlength=n), expected) < 1e-6
    rev = n - 1 - age_ranks(linear, n, M, seed=n + 2)
    assert chisquare_p(np.bincount(rev, minlength=n), expected) < 1e-6


def test_chi_square_on_a_million_items_in_50_bins():
    n, bins = 1_000_000, 50
    k = age_ranks(linear, n, M, seed=3)
    edges = np.linspace(0, n, bins + 1)
    expected = M * (edges[1:] ** 2 - edges[:-1] ** 2) / n**2
    counts = np.histogram(k, edges)[0]
    assert chisquare_p(counts, expected) > 1e-3
    assert chisquare_p(np.histogram(age_ranks(uniform, n, M, 4), edges)[0], expected) < 1e-6


@pytest.mark.parametrize("n", [3, 20, 1000])
def test_randomised_pit_is_uniform(n):
    rng = np.random.default_rng(11)
    k = age_ranks(linear, n, M, seed=12)
    cdf_below = (k / n) ** 2  # F(k-1) = (k/n)^2
    v = cdf_below + rng.random(M) * pmf(n)[k]
    assert stats.kstest(v, "uniform").pvalue > 1e-3


def test_mean_direction_and_newest_to_oldest_ratio():
    n = 20
    k = age_ranks(linear, n, M, seed=5)
    mean = (n - 1) * (4 * n + 1) / (6 * n)
    se = k.std() / np.sqrt(M)
    assert abs(k.mean() - mean) < 4 * se
    counts = np.bincount(k, minlength=n)
    assert counts.argmax() == n - 1
    small = age_ranks(linear, 4, M, seed=6)
    c = np.bincount(small, minlength=4)
    assert c[3] / c[0] == pytest.approx(2 * 4 - 1, rel=0.1)


def test_ring_wrap_around_samples_follow_the_law():
    s = Storage(10, 1, 1)
    for i in range(25):
        s.add(Transition(np.zeros(1), np.zeros(1), float(i), np.zeros(1), False))
    rng = np.random.default_rng(7)
    tags = s.gather(linear(len(s), M, rng)).reward.astype(int)
    assert tags.min() >= 15 and tags.max() <= 24
    assert chisquare_p(np.bincount(tags - 15, minlength=10), M * pmf(10)) > 1e-3


def test_single_item_is_always_returned():
    rng = np.random.default_rng(0)
    assert set(linear(1, 1000, rng)) == {0}
    assert set(uniform(1, 1000, rng)) == {0}


def test_same_seed_same_ranks():
    a = linear(1000, 256, np.random.default_rng(42))
    b = linear(1000, 256, np.random.default_rng(42))
    np.testing.assert_array_equal(a, b)
