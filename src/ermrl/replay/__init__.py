"""Replay: storage (ring arrays) x sampler x mixing (one buffer, ERM's key/non-key pair, or the
newest transition appended). A sampler is a rank function (uniform, linear) or a stateful
`Sampler` (PER and LAP: `PrioritySampler`; ERE: `RecentSampler`) under one `SingleReplay`.

Every replay has `add(Transition)`, `sample(n, rng, progress) -> Sample`, `update_priorities(
slots, td_abs)` (a no-op unless `prioritised`), `state()`/`restore()` and `len()`.
"""

from __future__ import annotations

from ermrl.config import RunConfig
from ermrl.replay.dual import DualReplay, SingleReplay, key_count, key_fraction
from ermrl.replay.prioritized import (
    PrioritizedReplay,
    PrioritySampler,
    annealed_beta,
    lap_priority,
    per_priority,
)
from ermrl.replay.recent import CombinedReplay, EREReplay, RecentSampler, ere_window
from ermrl.replay.samplers import SAMPLERS, RankFn, RankSampler, Sampler, linear, uniform
from ermrl.replay.storage import Storage
from ermrl.types import Transition

Replay = SingleReplay | DualReplay | CombinedReplay


def _per(cfg: RunConfig, storage: Storage) -> SingleReplay:
    p = cfg.per
    beta = annealed_beta(p.beta0, p.beta_end, cfg.warmup_steps / cfg.total_steps)
    return PrioritizedReplay(storage, per_priority(p.alpha, p.eps), beta, p.weight_norm)


def make_replay(cfg: RunConfig, obs_dim: int, act_dim: int) -> Replay:
    """The replay that `cfg.replay` names."""
    if cfg.replay == "erm":
        sampler = SAMPLERS[cfg.erm.within_buffer]
        if not cfg.erm.two_buffers:  # ablation: AN2N exploration, one buffer
            return SingleReplay(Storage(cfg.erm.non_capacity, obs_dim, act_dim), sampler)
        return DualReplay(Storage(cfg.erm.key_capacity, obs_dim, act_dim),
                          Storage(cfg.erm.non_capacity, obs_dim, act_dim), sampler, cfg.erm)
    storage = Storage(cfg.buffer_size, obs_dim, act_dim)
    if cfg.replay == "per":
        return _per(cfg, storage)
    if cfg.replay == "lap":
        return PrioritizedReplay(storage, lap_priority(cfg.lap.alpha, cfg.lap.min_priority))
    if cfg.replay == "ere":
        return EREReplay(storage, cfg.ere)
    if cfg.replay == "cer":
        base = _per(cfg, storage) if cfg.cer.base == "per" else \
            SingleReplay(storage, SAMPLERS[cfg.cer.base])
        return CombinedReplay(base, extra=cfg.cer.total == "bs+1")
    # uniform, linear, and pal (uniform sampling; its correction lives in the critic loss)
    return SingleReplay(storage, SAMPLERS.get(cfg.replay, uniform))


__all__ = ["SAMPLERS", "CombinedReplay", "DualReplay", "EREReplay", "PrioritizedReplay",
           "PrioritySampler", "RankFn", "RankSampler", "RecentSampler", "Replay", "Sampler",
           "SingleReplay", "Storage", "Transition", "annealed_beta", "ere_window", "key_count",
           "key_fraction", "lap_priority", "linear", "make_replay", "per_priority", "uniform"]
