"""Plain data types shared by replay, algorithms and the training loop (numpy only)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Batch(NamedTuple):
    """A minibatch of transitions, float32, leading axis = batch.

    `terminated` is 1.0 only for true terminals; a time-limit truncation stores 0.0 and the real
    final observation as `next_obs`, so the target bootstraps through it.
    """

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    weight: np.ndarray | None = None
    """Importance-sampling weights (PER); None means every row counts the same."""


class Sample(NamedTuple):
    """What a replay's `sample` returns."""

    batch: Batch
    index: np.ndarray
    """Ring slot of each row, to hand back to `update_priorities`."""
    from_key: np.ndarray
    """True where the row came from ERM's key buffer (diagnostics)."""
