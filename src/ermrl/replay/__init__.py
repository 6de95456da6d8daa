"""Replay: storage (ring arrays) x sampler x mixing (one buffer, ERM's key/non-key pair, or the
newest transition appended). A sampler is a rank function (uniform, linear) or a stateful
`Sampler` (PER and LAP: `PrioritySampler`; ERE: `RecentSampler`), under one `SingleReplay` or
under each of ERM's two buffers (`erm.within_buffer`: uniform, linear, per, lap). `make_replay`
builds from the settings groups (`ReplaySettings`), not a whole RunConfig; with n_step > 1 any
of them is fed n-step transitions (`NStepReplay`, nstep.py).

Every replay has `add(Transition)`, `sample(n, rng, progress) -> Sample`, `update_priorities(
slots, td_abs)` (a no-op unless `prioritised`), `state()`/`restore()` and `len()`.
"""

from __future__ import annotations

from typing import NamedTuple

from ermrl.core.config import CERConfig, EREConfig, ERMConfig, LAPConfig, PERConfig, RunConfig
from ermrl.core.types import Replay, Transition
from ermrl.replay.dual import DualReplay, key_count, key_fraction
from ermrl.replay.nstep import NStep, NStepReplay
from ermrl.replay.prioritized import (
    PrioritySampler,
    annealed_beta,
    lap_priority,
    per_priority,
    prioritized_replay,
)
from ermrl.replay.recent import CombinedReplay, RecentSampler, ere_replay, ere_window
from ermrl.replay.samplers import SAMPLERS, RankFn, RankSampler, Sampler, linear, uniform
from ermrl.replay.single import SingleReplay
from ermrl.replay.storage import Storage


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

    @classmethod
    def of(cls, cfg: RunConfig) -> ReplaySettings:
        return cls(cfg.buffer_size, cfg.warmup_steps / cfg.total_steps, cfg.erm, cfg.per, cfg.lap,
                   cfg.ere, cfg.cer, cfg.n_step, cfg.gamma)


def sampler(kind: str, capacity: int, s: ReplaySettings) -> Sampler | RankFn:
    """A buffer's sampler: a rank function (uniform, linear) or a sum tree of its own (per,
    lap), fresh for every buffer that asks."""
    if kind == "per":
        p = s.per
        return PrioritySampler(capacity, per_priority(p.alpha, p.eps),
                               annealed_beta(p.beta0, p.beta_end, s.warmup_fraction),
                               p.weight_norm)
    if kind == "lap":
        return PrioritySampler(capacity, lap_priority(s.lap.alpha, s.lap.min_priority))
    return SAMPLERS[kind]


def erm_replay(obs_dim: int, act_dim: int, s: ReplaySettings,
               cap: int | None = None) -> SingleReplay | DualReplay:
    """ERM's key and non-key buffers (at most `cap` rows each), each with `within_buffer`'s
    sampler; one buffer when `two_buffers` is off."""
    c = s.erm
    key_n, non_n = (min(cap, c.key_capacity), min(cap, c.non_capacity)) if cap else (
        c.key_capacity, c.non_capacity)
    if not c.two_buffers:  # ablation: AN2N exploration, one buffer
        return SingleReplay(Storage(non_n, obs_dim, act_dim), sampler(c.within_buffer, non_n, s))
    return DualReplay(Storage(key_n, obs_dim, act_dim), Storage(non_n, obs_dim, act_dim),
                      (sampler(c.within_buffer, key_n, s), sampler(c.within_buffer, non_n, s)), c)


def make_replay(kind: str, obs_dim: int, act_dim: int, s: ReplaySettings | None = None) -> Replay:
    """The replay that `kind` (RunConfig.replay) names, from its settings groups (default:
    every group's defaults), fed n-step transitions when s.n_step > 1."""
    s = ReplaySettings() if s is None else s
    replay = one_step_replay(kind, obs_dim, act_dim, s)
    return replay if s.n_step == 1 else NStepReplay(replay, s.n_step, s.gamma)


def one_step_replay(kind: str, obs_dim: int, act_dim: int, s: ReplaySettings) -> Replay:
    if kind == "erm":
        return erm_replay(obs_dim, act_dim, s)
    storage = Storage(s.buffer_size, obs_dim, act_dim)
    if kind in ("per", "lap"):
        return SingleReplay(storage, sampler(kind, s.buffer_size, s))
    if kind == "ere":
        return ere_replay(storage, s.ere)
    if kind == "cer":
        base = SingleReplay(storage, sampler(s.cer.base, s.buffer_size, s))
        return CombinedReplay(base, extra=s.cer.total == "bs+1")
    # uniform, linear, and pal (uniform sampling; its correction lives in the critic loss)
    return SingleReplay(storage, SAMPLERS.get(kind, uniform))


__all__ = [
    "SAMPLERS",
    "CombinedReplay",
    "DualReplay",
    "NStep",
    "NStepReplay",
    "PrioritySampler",
    "RankFn",
    "RankSampler",
    "RecentSampler",
    "Replay",
    "ReplaySettings",
    "Sampler",
    "SingleReplay",
    "Storage",
    "Transition",
    "annealed_beta",
    "ere_replay",
    "ere_window",
    "erm_replay",
    "key_count",
    "key_fraction",
    "lap_priority",
    "linear",
    "make_replay",
    "per_priority",
    "prioritized_replay",
    "sampler",
    "uniform",
]
