"""Mixing: one buffer, or ERM's key / non-key pair with the scheduled key fraction (spec 4.2-4.3).

Key-ness is decided outside: the loop calls `add(..., key=...)`. `sample` returns the batch and a
per-row "came from the key buffer" mask, and leaves no state behind for a later call.
"""

from __future__ import annotations

import math

import numpy as np

from ermrl.config import ERMConfig
from ermrl.replay.samplers import Sampler
from ermrl.replay.storage import Storage
from ermrl.types import Batch


class SingleReplay:
    """One ring buffer and one sampler (uniform or linear)."""

    def __init__(self, storage: Storage, sampler: Sampler) -> None:
        self.storage, self.sampler = storage, sampler

    def __len__(self) -> int:
        return len(self.storage)

    def add(self, obs, action, reward, next_obs, terminated, key: bool = False) -> None:  # type: ignore[no-untyped-def]
        self.storage.add(obs, action, reward, next_obs, terminated)

    def state(self) -> dict:
        return {"storage": self.storage.state()}

    def restore(self, s: dict) -> None:
        self.storage.restore(s["storage"])

    def sample(self, n: int, rng: np.random.Generator, progress: float) -> tuple[Batch, np.ndarray]:
        ranks = self.sampler(len(self.storage), n, rng)
        return self.storage.gather(ranks), np.zeros(n, bool)


def key_fraction(cfg: ERMConfig, progress: float) -> float:
    """rho_t = clip(min(Prt_t, K_t), 0, 1) with progress = t/T (float64)."""
    prt = cfg.prt_start + (cfg.prt_end - cfg.prt_start) * progress
    return min(max(min(prt, cfg.k_t_coef * progress), 0.0), 1.0)


def key_count(cfg: ERMConfig, progress: float, batch: int, n_key: int, n_non: int) -> int:
    """How many of `batch` rows come from the key buffer (spec 4.3, every fallback in one place)."""
    if cfg.schedule_mode == "fraction":
        wanted = math.floor(key_fraction(cfg, progress) * batch + 0.5)
    else:  # "count": K_t is a number of samples, 0 -> k_t_coef
        prt = cfg.prt_start + (cfg.prt_end - cfg.prt_start) * progress
        wanted = min(math.floor(prt * batch + 0.5), math.floor(cfg.k_t_coef * progress))
    n1 = min(max(wanted, 0), n_key, batch)  # a small key buffer's shortfall goes to non-key
    if n_key < cfg.min_key_size:
        n1 = 0
    if n_non == 0 and n_key > 0:  # degenerate: only key transitions exist
        n1 = batch
    return n1


class DualReplay:
    """ERM: key and non-key ring buffers; a batch is `key_count` key rows then the non-key rows."""

    def __init__(self, key: Storage, non: Storage, sampler: Sampler, cfg: ERMConfig) -> None:
        self.key, self.non, self.sampler, self.cfg = key, non, sampler, cfg

    def __len__(self) -> int:
        return len(self.key) + len(self.non)

    def add(self, obs, action, reward, next_obs, terminated, key: bool = False) -> None:  # type: ignore[no-untyped-def]
        (self.key if key else self.non).add(obs, action, reward, next_obs, terminated)

    def state(self) -> dict:
        return {"key": self.key.state(), "non": self.non.state()}

    def restore(self, s: dict) -> None:
        self.key.restore(s["key"])
        self.non.restore(s["non"])

    def sample(self, n: int, rng: np.random.Generator, progress: float) -> tuple[Batch, np.ndarray]:
        n1 = key_count(self.cfg, progress, n, len(self.key), len(self.non))
        parts = []
        if n1 > 0:
            parts.append(self.key.gather(self.sampler(len(self.key), n1, rng)))
        if n - n1 > 0:
            parts.append(self.non.gather(self.sampler(len(self.non), n - n1, rng)))
        batch = Batch(*(np.concatenate(cols) for cols in zip(*parts)))
        mask = np.zeros(n, bool)
        mask[:n1] = True
        return batch, mask
