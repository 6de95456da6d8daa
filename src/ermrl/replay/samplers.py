"""Samplers: (stored size n, batch size b, rng) -> recency ranks in [0, n), 0 = newest.

Each is a pure function over ranks, so wrap-around never reaches it (spec section 9).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Sampler = Callable[[int, int, np.random.Generator], np.ndarray]


def uniform(n: int, b: int, rng: np.random.Generator) -> np.ndarray:
    """Every stored transition equally likely, i.i.d. with replacement."""
    return rng.integers(0, n, size=b)


def linear(n: int, b: int, rng: np.random.Generator) -> np.ndarray:
    """The paper's "linear distribution": P(age rank k from the oldest) = (2k+1)/n^2.

    In recency ranks r = n-1-k (0 = newest) that is P(r) = (2n-2r-1)/n^2. The minimum of two
    independent uniform ranks has exactly this law, since P(min >= r) = ((n-r)/n)^2 (spec 9.2,
    method A, mirrored): exact, integer-only, O(1) per draw, no weight vector.
    """
    return rng.integers(0, n, size=(2, b)).min(axis=0)


SAMPLERS: dict[str, Sampler] = {"uniform": uniform, "linear": linear}
