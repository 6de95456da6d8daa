"""What the rest of ermrl knows of a sampler and of a replay kind, declared once for each
(kinds.py): how to build it from its settings groups, which groups it reads (what a resume and a
sweep's skip compare), the critic loss it asks for, what it holds in memory, and the checks of
its combination with the rest of a run. Nothing else names a replay kind."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, NamedTuple

from ermrl.core.config import (
    CERConfig,
    EREConfig,
    ERMConfig,
    LAPConfig,
    PERConfig,
    RunConfig,
    plugin_groups,
)

if TYPE_CHECKING:
    from ermrl.core.types import Replay
    from ermrl.replay.samplers import RankFn, Sampler


class ReplaySettings(NamedTuple):
    """The settings groups a replay is built from: a RunConfig's (`of`), or anyone's own
    (ermrl.sb3's buffers)."""

    buffer_size: int = 1_000_000
    warmup_fraction: float = 0.0
    """warmup_steps / total_steps: PER's beta anneals from the first update."""
    erm: ERMConfig = ERMConfig()
    per: PERConfig = PERConfig()
    lap: LAPConfig = LAPConfig()
    ere: EREConfig = EREConfig()
    cer: CERConfig = CERConfig()
    n_step: int = 1
    """Steps summed per stored transition (1: one-step transitions, no wrapper)."""
    gamma: float = 0.99
    """The discount the n-step sums and their gamma^n' use (the learner's)."""
    groups: Mapping[str, Any] = MappingProxyType({})
    """The settings groups of kinds from the user's own package, by name (a sampler of your own
    reads its `SamplerSpec.settings` here; core.config.with_groups)."""

    @classmethod
    def of(cls, cfg: RunConfig) -> ReplaySettings:
        return cls(cfg.buffer_size, cfg.warmup_steps / cfg.total_steps, cfg.erm, cfg.per, cfg.lap,
                   cfg.ere, cfg.cer, cfg.n_step, cfg.gamma, MappingProxyType(plugin_groups(cfg)))


def _none(_: object) -> frozenset[str]:
    return frozenset()


@dataclass(frozen=True)
class SamplerSpec:
    """How one buffer draws its rows: a rank function or a `Sampler` of its own, fresh for
    every buffer that asks (ERM's two each get one)."""

    name: str
    make: Callable[[int, ReplaySettings], Sampler | RankFn]
    """(the buffer's capacity, settings) -> the sampler."""
    groups: frozenset[str] = frozenset()
    loss: str = "mse"
    """The critic loss it goes with: 'mse' (importance-weighted where the batch has weights) or
    'huber' (LAP's)."""
    trees: Callable[[ReplaySettings], int] = lambda s: 0
    """Segment trees it keeps over the buffer's capacity (the memory check counts them)."""
    prioritized: bool = False
    """Whether it needs the learner's |TD errors| back (update_priorities)."""
    settings: type | None = None
    """The dataclass of a settings group of its own, named as the sampler (`--NAME.*`, and
    NAME in `groups`): a plugin's (docs/extending.md); the built-ins' groups are RunConfig's."""


@dataclass(frozen=True)
class ReplaySpec:
    """One --replay kind."""

    name: str
    make: Callable[[int, int, ReplaySettings], Replay]
    """(obs_dim, act_dim, settings) -> the one-step replay (make_replay adds n-step)."""
    storages: Callable[[ReplaySettings], tuple[list[int], str]]
    """Each storage's capacity and the sampler inside them, by name."""
    groups: Callable[[ReplaySettings], frozenset[str]] = _none
    """The settings groups it reads besides its sampler's."""
    loss: Callable[[ReplaySettings], str | None] = lambda s: None
    """Its own critic loss ('pal'), or None for its sampler's."""
    check: Callable[[RunConfig], tuple[str, str] | None] = lambda cfg: None
    """(field, what it needs) where the rest of the run does not go with it."""
    settings: type | None = None
    """As SamplerSpec.settings: a plugin's own group, named as the replay (NAME in what
    `groups` returns)."""
