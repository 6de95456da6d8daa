"""Exploration: the baseline noises (`noise.py`), AN2N (`an2n.py`) and its dilemma memory
(`dilemma.py`). The loop talks to an explorer through `core.types.Explorer`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

from ermrl.core.config import AN2NConfig, ERMConfig, RunConfig
from ermrl.core.errors import ConfigError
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


@dataclass(frozen=True)
class ExplorerSpec:
    """One --explore kind, declared once: how to build it and the settings groups it reads
    (what a resume and a sweep's skip compare)."""

    name: str
    make: Callable[[ExploreSettings, int, bool], Explorer]
    """(settings, obs_dim, stochastic policy) -> the explorer."""
    groups: frozenset[str] = frozenset()
    memory: Callable[[ExploreSettings, int, int, int], int] | None = None
    """(settings, obs_dim, evaluation rounds, total steps) -> the bytes it holds at its
    fullest, for the memory check; None where that is nothing worth counting."""

    @property
    def label(self) -> str:
        return self.name.upper()


def _an2n_memory(s: ExploreSettings, obs_dim: int, evals: int, total_steps: int) -> int:
    """The dilemma memory's float32 rows and the quantile gate's float64 window."""
    a = s.an2n
    return (min(a.dilemma_capacity, a.k_dilemma * evals) * obs_dim * 4
            + min(a.quantile_window, total_steps) * 8)


EXPLORERS: dict[str, ExplorerSpec] = {spec.name: spec for spec in (
    # the baseline: SAC's own policy sample when the policy is stochastic, else Gaussian noise
    ExplorerSpec("gaussian", lambda s, obs_dim, stochastic: PolicySample() if stochastic
                 else GaussianNoise(s.expl_noise)),
    # its key schedule (prt_start, prt_end) lives in the erm group
    ExplorerSpec("an2n", lambda s, obs_dim, stochastic: AN2N(s.an2n, s.erm, obs_dim, stochastic,
                                                             s.gamma),
                 frozenset({"erm", "an2n"}), memory=_an2n_memory),
)}


def explorer_spec(name: str) -> ExplorerSpec:
    if name not in EXPLORERS:
        raise ConfigError(f"no explorer '{name}'; the explorers are {', '.join(EXPLORERS)}")
    return EXPLORERS[name]


def make_explorer(s: ExploreSettings, obs_dim: int, stochastic: bool) -> Explorer:
    return explorer_spec(s.explore).make(s, obs_dim, stochastic)


__all__ = [
    "AN2N",
    "EXPLORERS",
    "ExploreSettings",
    "ExplorerSpec",
    "GaussianNoise",
    "KeyGate",
    "PolicySample",
    "RunningMean",
    "Stateless",
    "explorer_spec",
    "make_explorer",
]
