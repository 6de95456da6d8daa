"""Replay: storage (ring arrays) x sampler (ranks) x mixing (single or key/non-key buffers)."""

from __future__ import annotations

from ermrl.config import RunConfig
from ermrl.replay.dual import DualReplay, SingleReplay, key_count, key_fraction
from ermrl.replay.samplers import SAMPLERS, Sampler, linear, uniform
from ermrl.replay.storage import Storage


def make_replay(cfg: RunConfig, obs_dim: int, act_dim: int) -> SingleReplay | DualReplay:
    """The replay that `cfg.replay` names."""
    if cfg.replay == "erm":
        sampler = SAMPLERS[cfg.erm.within_buffer]
        if not cfg.erm.two_buffers:  # ablation: AN2N exploration, one buffer
            return SingleReplay(Storage(cfg.erm.non_capacity, obs_dim, act_dim), sampler)
        return DualReplay(Storage(cfg.erm.key_capacity, obs_dim, act_dim),
                          Storage(cfg.erm.non_capacity, obs_dim, act_dim), sampler, cfg.erm)
    return SingleReplay(Storage(cfg.buffer_size, obs_dim, act_dim), SAMPLERS[cfg.replay])


__all__ = ["SAMPLERS", "DualReplay", "Sampler", "SingleReplay", "Storage", "key_count",
           "key_fraction", "linear", "make_replay", "uniform"]
