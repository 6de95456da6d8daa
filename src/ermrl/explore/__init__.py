"""Exploration: the baseline noises (`noise.py`), AN2N (`an2n.py`) and its dilemma memory
(`dilemma.py`). The loop talks to an explorer through `core.types.Explorer`."""

from __future__ import annotations

from typing import NamedTuple

from ermrl.core.config import AN2NConfig, ERMConfig, RunConfig
from ermrl.core.types import Explorer
from ermrl.explore.an2n import AN2N, KeyGate, RunningMean
from ermrl.explore.noise import GaussianNoise, PolicySample, Stateless


class ExploreSettings(NamedTuple):
    """What an explorer is built from: a RunConfig's (`of`) or anyone's own (ermrl.sb3)."""

    explore: str = RunConfig.explore
    an2n: AN2NConfig = AN2NConfig()
    erm: ERMConfig = ERMConfig()
    expl_noise: float = RunConfig.expl_noise
    gamma: float = RunConfig.gamma
    """The discount AN2N's return-to-go scores dilemma states with."""

    @classmethod
    def of(cls, cfg: RunConfig) -> ExploreSettings:
        return cls(cfg.explore, cfg.an2n, cfg.erm, cfg.expl_noise, cfg.gamma)


def make_explorer(s: ExploreSettings, obs_dim: int, stochastic: bool) -> Explorer:
    """AN2N, or the baseline: SAC's own policy sample when `stochastic`, else Gaussian noise."""
    if s.explore == "an2n":
        return AN2N(s.an2n, s.erm, obs_dim, stochastic, s.gamma)
    return PolicySample() if stochastic else GaussianNoise(s.expl_noise)


__all__ = [
    "AN2N",
    "ExploreSettings",
    "GaussianNoise",
    "KeyGate",
    "PolicySample",
    "RunningMean",
    "Stateless",
    "make_explorer",
]
