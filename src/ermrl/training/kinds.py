"""A run's kinds, looked up by the names its config gives: --algo in `algos.ALGOS`, --replay in
`replay.REPLAYS`, --explore in `explore.EXPLORERS`, each declared once in its own package. Here
is only what follows from the three together: the settings groups a run reads, the critic loss
its replay asks of its algorithm (the TD loss), the checks of the combination, and the built parts.

An unknown name is one line naming the known ones, never a fallback. A kind from the user's own
package ('package.module:NAME') is looked up here once plugins.py has loaded it."""

from __future__ import annotations

from typing import Any

from ermrl.algos import ALGOS, Agent, AlgoSpec, LearnerSettings
from ermrl.core import results
from ermrl.core.checks import validate as validate_fields
from ermrl.core.config import RANDOM, RunConfig, from_dict
from ermrl.core.errors import ConfigError, ErmrlError
from ermrl.explore import explorer_spec
from ermrl.replay import ReplaySettings, kinds, replay_spec
from ermrl.training import plugins


def algo(name: str) -> AlgoSpec:
    if name not in ALGOS:
        raise ConfigError(f"--algo '{name}': no such algorithm; the algorithms are "
                          f"{', '.join(ALGOS)} (and {RANDOM}, the random policy)")
    return ALGOS[name]


def groups_read(cfg: RunConfig) -> frozenset[str]:
    """The settings groups (td3, sac, erm, ...) this run's numbers depend on. The others are
    recorded in config.json but compared nowhere, so a run made before one of their defaults
    changed still counts as the same run (a sweep's skip, a resume's check)."""
    if cfg.algo == RANDOM:
        return frozenset()
    own = algo(cfg.algo).group
    return (frozenset({own} if own else ()) | kinds.groups(replay_spec(cfg.replay),
                                                           ReplaySettings.of(cfg))
            | explorer_spec(cfg.explore).groups)


def comparable(config: dict[str, Any]) -> dict[str, Any]:
    """results.comparable with the groups this run reads; a config whose kinds are not known
    here (nor loaded from the user's package: nothing is imported) is compared as written."""
    def read(cfg: RunConfig) -> frozenset[str]:
        try:
            return groups_read(cfg)
        except ErmrlError:
            raise ValueError from None

    def parse(d: dict[str, Any]) -> RunConfig:
        if (cls := plugins.known(d)) is None:
            raise ValueError("a kind that is not loaded")
        return from_dict(d, cls)
    return results.comparable(config, read, parse)


def td_loss(cfg: RunConfig) -> str:
    """'mse' (importance-weighted where the batch has weights), 'huber' (LAP) or 'pal'."""
    return kinds.loss(replay_spec(cfg.replay), ReplaySettings.of(cfg))


def validate(cfg: RunConfig) -> None:
    """Every field's check (core.checks), then the kinds' names and their combination; before
    anything is written."""
    validate_fields(cfg)
    if cfg.algo == RANDOM:
        return
    algo(cfg.algo)
    explorer_spec(cfg.explore)
    groups_read(cfg)  # the replay's sampler too (--erm.within-buffer)
    if (bad := replay_spec(cfg.replay).check(cfg)) is not None:
        raise ConfigError(f"--{bad[0].replace('_', '-')} {bad[1]}")


def learner_settings(cfg: RunConfig) -> LearnerSettings:
    return LearnerSettings.of(cfg, td_loss(cfg))


def make_agent(cfg: RunConfig, obs_dim: int, act_dim: int) -> Agent:
    return algo(cfg.algo).make(learner_settings(cfg), obs_dim, act_dim)
