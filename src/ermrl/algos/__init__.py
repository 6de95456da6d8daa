"""Algorithm registry: name -> make(LearnerSettings, obs_dim, act_dim) -> Agent."""

from __future__ import annotations

from ermrl.algos import ddpg, sac, td3
from ermrl.algos.common import Agent, LearnerSettings
from ermrl.core.config import RunConfig

REGISTRY = {"ddpg": ddpg.make, "td3": td3.make, "sac": sac.make}


def make_agent(cfg: RunConfig, obs_dim: int, act_dim: int) -> Agent:
    return REGISTRY[cfg.algo](LearnerSettings.of(cfg), obs_dim, act_dim)


__all__ = ["REGISTRY", "Agent", "LearnerSettings", "make_agent"]
