"""The six ermrl.sb3 replay buffers, each a thin face over `ermrl.replay`: the same storage,
samplers and mixing the ermrl loop uses, so there is one implementation of every scheme
(docs/sb3.md; what they share with SB3's interface is in adapter.py).
"""

from __future__ import annotations

import warnings
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from ermrl.core.config import CERConfig, EREConfig, ERMConfig, LAPConfig, PERConfig
from ermrl.core.errors import ConfigError
from ermrl.core.fields import is_import_path
from ermrl.replay import (
    SAMPLERS,
    CombinedReplay,
    ReplaySettings,
    SingleReplay,
    Storage,
    annealed_beta,
    ere_replay,
    erm_replay,
    sampler,
    sampler_spec,
)
from ermrl.sb3.adapter import PRIORITIZED_ALGOS, ErmrlReplayBuffer
from ermrl.sb3.options import OptionError, buffer_settings

__all__ = ["BUFFERS", "PRIORITIZED_ALGOS", "CERReplayBuffer", "EREReplayBuffer", "ERMReplayBuffer",
           "ErmrlReplayBuffer", "LAPReplayBuffer", "LinearReplayBuffer", "PrioritizedReplayBuffer",
           "SamplerReplayBuffer"]


class LinearReplayBuffer(ErmrlReplayBuffer):
    """One buffer, recency-weighted: P(rank r from the newest) = (2n - 2r - 1) / n^2."""

    def _make(self, capacity: int, obs_dim: int, act_dim: int) -> Any:
        return SingleReplay(Storage(capacity, obs_dim, act_dim),
                            sampler("linear", capacity, ReplaySettings()))


class ERMReplayBuffer(ErmrlReplayBuffer):
    """ERM: key and non-key buffers, min(0.4 - 0.2 t/T, 50 t/T) of each batch from the key one,
    linear sampling inside each (`erm=` an ERMConfig or a dict of its fields)."""

    kind, group, needs_progress = "erm", ("erm", ERMConfig), True

    def _make(self, capacity: int, obs_dim: int, act_dim: int, erm: ERMConfig) -> Any:
        self.erm = erm
        if sampler_spec(self.erm.within_buffer).prioritized:
            raise ValueError(f"ERMReplayBuffer: within_buffer={self.erm.within_buffer!r} needs an "
                             "algorithm that explores with AN2N and applies priorities at once, "
                             "which ermrl.sb3 has not; ermrl's own loop has it (ermrl train --erm "
                             f"--erm.within-buffer {self.erm.within_buffer})")
        # One buffer's capacity is SB3's buffer_size at most.
        return erm_replay(obs_dim, act_dim, ReplaySettings(erm=self.erm), cap=capacity)

    def key_fraction(self) -> float:
        """Share of key rows in the latest batch."""
        return float(np.mean(self.last_from_key)) if self.last_from_key is not None else 0.0

    UNFLAGGED_WARNING_AFTER = 1000  # transitions

    def add(self, obs: np.ndarray, next_obs: np.ndarray, action: np.ndarray, reward: np.ndarray,
            done: np.ndarray, infos: list[dict[str, Any]]) -> None:
        # Whether anyone marks key transitions: AN2N's algorithms (next_keys) or the env
        # (info["erm_key"]). Without either, ERM is plain linear replay, which deserves a word.
        self.flagged = getattr(self, "flagged", False) or self.next_keys is not None or any(
            "erm_key" in info for info in infos)
        super().add(obs, next_obs, action, reward, done, infos)
        if not self.flagged and self.added >= self.UNFLAGGED_WARNING_AFTER and \
                not getattr(self, "warned", False):
            self.warned = True
            warnings.warn(f"ERMReplayBuffer has received {self.added} transitions and no key "
                          "flag: nothing marks key transitions, so it samples as plain linear "
                          "replay. Use ermrl.sb3's ERMTD3/ERMSAC/ERMDDPG (AN2N flags them) or "
                          "set info['erm_key'] in an env wrapper", UserWarning, stacklevel=2)


class PrioritizedReplayBuffer(ErmrlReplayBuffer):
    """PER, proportional (Schaul et al. 2016): leaves (|delta| + eps)^alpha in a sum tree,
    importance weights (N P)^-beta over their maximum, beta annealed from the first update."""

    kind, group, needs_progress = "per", ("per", PERConfig), True
    needs_algorithm = PRIORITIZED_ALGOS
    td_loss = "weighted_mse"

    def _make(self, capacity: int, obs_dim: int, act_dim: int, per: PERConfig) -> Any:
        self.per = per  # beta's schedule is set again by start_learning
        return SingleReplay(Storage(capacity, obs_dim, act_dim),
                            sampler("per", capacity, ReplaySettings(per=self.per)))

    def start_learning(self, learning_starts: int, total_timesteps: int) -> None:
        """beta0 at the first update, beta_end at the last, as in ermrl's loop."""
        p = self.per
        self.replay.sampler.beta = annealed_beta(p.beta0, p.beta_end, learning_starts / total_timesteps)


class LAPReplayBuffer(ErmrlReplayBuffer):
    """LAP (Fujimoto et al. 2020): leaves max(|delta|, 1)^alpha, no weights; the algorithm uses
    the Huber loss with threshold `min_priority`."""

    kind, group = "lap", ("lap", LAPConfig)
    needs_algorithm = PRIORITIZED_ALGOS
    td_loss = "huber"

    def _make(self, capacity: int, obs_dim: int, act_dim: int, lap: LAPConfig) -> Any:
        c = self.lap = lap
        self.kappa = c.min_priority
        return SingleReplay(Storage(capacity, obs_dim, act_dim),
                            sampler("lap", capacity, ReplaySettings(lap=c)))


class EREReplayBuffer(ErmrlReplayBuffer):
    """ERE (Wang & Ross 2019): uniform over the c_k newest transitions, c_k shrinking over a
    phase of updates. mode='per_step' (the default here, for SB3's train_freq=1) or 'episodic'
    (the paper: use train_freq=(1, "episode"), gradient_steps=-1, one env)."""

    kind, group, needs_progress = "ere", ("ere", EREConfig), True
    group_defaults: ClassVar[dict[str, Any]] = {"mode": "per_step"}  # a dict without mode too

    def _make(self, capacity: int, obs_dim: int, act_dim: int, ere: EREConfig) -> Any:
        c = self.ere = ere
        if c.mode == "episodic" and self.n_envs > 1:
            raise ValueError("EREReplayBuffer's episodic mode needs one env (its phases follow "
                             "one episode): use ere=dict(mode='per_step') with n_envs > 1")
        self.episode_steps = 0
        return ere_replay(Storage(capacity, obs_dim, act_dim), c)

    def on_add(self, episode_end: bool) -> None:
        self.episode_steps += 1
        if episode_end and self.ere.mode == "episodic":
            self.replay.start_phase(self.episode_steps)
            self.episode_steps = 0


class CERReplayBuffer(ErmrlReplayBuffer):
    """CER (Zhang & Sutton 2017): the newest transition joins every batch; the rest uniform or
    linear (cer=dict(base='linear'))."""

    kind, group = "cer", ("cer", CERConfig)

    def _make(self, capacity: int, obs_dim: int, act_dim: int, cer: CERConfig) -> Any:
        c = self.cer = cer
        if sampler_spec(c.base).prioritized:
            raise ValueError(f"CERReplayBuffer: base={c.base!r} is not offered for SB3; use "
                             "base='uniform' or 'linear'")
        return CombinedReplay(SingleReplay(Storage(capacity, obs_dim, act_dim),
                                           sampler(c.base, capacity, ReplaySettings(cer=c))),
                              extra=c.total == "bs+1")


class SamplerReplayBuffer(ErmrlReplayBuffer):
    """One buffer over any sampler by name: a built-in one that needs no priorities ('uniform',
    'linear'), or one of your package's, `sampler='fewest:FEWEST'`, its settings group a keyword
    of its own (`fewest=dict(choices=3)`; docs/extending.md)."""

    kind = "uniform"

    @classmethod
    def checked_options(cls, options: dict[str, Any], batch_size: int | None = None,
                        ) -> dict[str, Any]:
        from ermrl.training import plugins  # a sampler from the user's package, named by them

        options = dict(options)
        name = options.pop("sampler", "uniform")
        if not isinstance(name, str) or not (name in SAMPLERS or is_import_path(name)):
            raise OptionError(f"{cls.__name__}: sampler={name!r} is no sampler; give one of "
                              f"{', '.join(n for n in SAMPLERS if not is_import_path(n))} or an import "
                              "path 'package.module:NAME'")
        try:
            config = plugins.load({"replay": name}, where=f"{cls.__name__}")
        except ConfigError as e:
            raise OptionError(f"{cls.__name__}: {e}") from None
        spec = sampler_spec(name)
        if spec.prioritized:
            raise OptionError(f"{cls.__name__}: sampler={name!r} needs priorities back from the "
                              "algorithm: use PrioritizedReplayBuffer or LAPReplayBuffer with "
                              "PERTD3, PERSAC or PERDDPG")
        group = (spec.name, spec.settings) if spec.settings is not None else None
        groups = buffer_settings(cls.__name__, name, group, {}, options, batch_size, config)
        return {"name": name, "groups": groups}

    def _make(self, capacity: int, obs_dim: int, act_dim: int, name: str,
              groups: dict[str, Any]) -> Any:
        self.sampler_name = name
        return SingleReplay(Storage(capacity, obs_dim, act_dim),
                            sampler(name, capacity, ReplaySettings(groups=MappingProxyType(groups))))


# each class names the --replay kind it serves (`kind`), checked against replay.REPLAYS by a test
BUFFERS = {b.kind: b for b in (LinearReplayBuffer, ERMReplayBuffer, PrioritizedReplayBuffer,
                               LAPReplayBuffer, EREReplayBuffer, CERReplayBuffer)}
