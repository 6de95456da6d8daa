"""The baseline explorers, which do not look at the observation (docs/method.md §4's "small"
noise on its own): Gaussian noise on DDPG/TD3's deterministic action, SAC's own policy sample.

An explorer maps (obs, loc, scale, rng, progress) to (action, is_key). `loc, scale` come from the
agent's `behaviour`: DDPG/TD3 give (mu(s), 0), SAC gives its pre-tanh mean and std. Actions are in
[-1, 1], so max_action = 1. All noise comes from the numpy generator passed in.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ermrl.explore.dilemma import Episode, QFn, ValueFn


class Stateless:
    """The baselines: no memory, no train.csv columns of their own, nothing to learn from an
    evaluation round."""

    train_columns: tuple[str, ...] = ()

    def state(self) -> dict:
        return {}

    def restore(self, s: dict) -> None:
        pass

    def observe_evaluation(self, episodes: Sequence[Episode], value: ValueFn | None,
                           q: QFn | None = None) -> None:
        pass

    def train_row(self, steps: int) -> dict:
        return {}


class GaussianNoise(Stateless):
    """DDPG/TD3 baseline: a = clip(mu + N(0, std^2), -1, 1)."""

    def __init__(self, std: float) -> None:
        self.std = std

    def __call__(self, obs, loc, scale, rng, progress):
        return np.clip(loc + self.std * rng.standard_normal(loc.shape), -1.0, 1.0), False


class PolicySample(Stateless):
    """SAC baseline: a = tanh(mean + std * xi)."""

    def __call__(self, obs, loc, scale, rng, progress):
        return np.tanh(loc + scale * rng.standard_normal(loc.shape)), False
