"""ermrl's replays behind Stable-Baselines3's replay-buffer interface (docs/sb3.md).

Each class is a thin face over `ermrl.replay`: the same storage, samplers and mixing the ermrl
loop uses, so there is one implementation of every scheme. A buffer takes SB3's constructor
arguments, stores what SB3's `_store_transition` hands it, and returns SB3's
`ReplayBufferSamples` (torch tensors on the model's device); sbx's algorithms take the same
classes. What a buffer cannot know by itself comes from outside:

- progress t/T (ERM's key fraction, PER's beta, ERE's eta): set by ermrl's SB3 algorithms
  before each update, or counted from `total_timesteps=` with any other algorithm;
- key flags (ERM): routed by `ERMTD3`/`ERMSAC`/`ERMDDPG` from AN2N, or read from
  `info["erm_key"]` where an env wrapper marks key transitions itself;
- importance weights and TD errors (PER, LAP): only `PERTD3`/`PERSAC`/`PERDDPG` use them, so
  these buffers refuse to be built by any other algorithm.
"""

from __future__ import annotations

import inspect
import warnings
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from ermrl.config import CERConfig, EREConfig, ERMConfig, LAPConfig, PERConfig
from ermrl.replay import (
    CombinedReplay,
    EREReplay,
    ReplaySettings,
    SingleReplay,
    Storage,
    Transition,
    annealed_beta,
    erm_replay,
    sampler,
)

PRIORITISED_ALGOS = "ermrl.sb3.PERTD3, PERSAC or PERDDPG"
LEARN = "learn"  # total_timesteps=LEARN: learn()'s T, told by ermrl.sb3.schedule.LearnSchedule


def _config(cls: type, value: Any) -> Any:
    """A config dataclass from itself, a dict of its fields, or None (the defaults)."""
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        try:
            return cls(**value)
        except TypeError as e:
            raise ValueError(f"{cls.__name__}: {e}") from None
    raise ValueError(f"expected a {cls.__name__} or a dict of its fields, got {value!r}")


class ErmrlReplayBuffer(ReplayBuffer):
    """The shared adapter. Subclasses say which ermrl replay they build (`_make`).

    It subclasses SB3's `ReplayBuffer` because SB3's `load_replay_buffer` asserts that type, but
    it does not run that class's constructor, which would allocate SB3's own arrays."""

    needs_progress = False  # does sampling depend on t/T?
    needs_algorithm: str | None = None  # which algorithms can serve it (None: any)

    def __init__(
        self, buffer_size: int, observation_space: spaces.Space, action_space: spaces.Space,
        device: th.device | str = "auto", n_envs: int = 1, optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True, *, total_timesteps: int | str | None = None,
        seed: int | None = None, algorithm: str | None = None, priorities: bool = False,
        **kwargs: Any,
    ) -> None:
        name = type(self).__name__
        if not isinstance(observation_space, spaces.Box):
            raise ValueError(f"{name} needs a Box observation space, got {observation_space}; "
                             "flatten Dict observations (gymnasium's FlattenObservation)")
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"{name} serves continuous actions (a Box), got {action_space}")
        if optimize_memory_usage:
            raise ValueError(f"{name} already stores each observation once, exactly across "
                             "episode ends: leave optimize_memory_usage=False")
        if self.needs_algorithm and not priorities:
            raise ValueError(f"{name} needs an algorithm that applies its importance weights "
                             f"and sends back TD errors: use {self.needs_algorithm}")
        self._progress: float | None = None
        if self.needs_progress and algorithm is None and not priorities and not total_timesteps:
            raise ValueError(f"{name} follows t/T: pass replay_buffer_kwargs=dict(total_timesteps="
                             "'learn') and learn(..., callback=ermrl.sb3.schedule.LearnSchedule()), "
                             "or total_timesteps=N (learn()'s N), or use an ermrl.sb3 algorithm")
        BaseBuffer.__init__(self, buffer_size, observation_space, action_space, device, n_envs)
        self.optimize_memory_usage = False
        self.handle_timeout_termination = handle_timeout_termination
        self.total_timesteps, self.algorithm, self.priorities = total_timesteps, algorithm, priorities
        # SB3 seeds numpy's global generator from the model's seed just before it builds the
        # buffer, so a seed drawn from it makes the buffer's draws follow the model's seed.
        self.rng = np.random.default_rng(np.random.randint(2**31) if seed is None else seed)
        self.obs_dim = int(np.prod(self.obs_shape))
        own = set(inspect.signature(self._make).parameters) - {"capacity", "obs_dim", "act_dim"}
        if set(kwargs) - own:
            known = ", ".join([*sorted(own), "total_timesteps", "seed"])
            raise ValueError(f"{name} has no option {', '.join(sorted(set(kwargs) - own))}; "
                             f"it takes {known} (and SB3's buffer arguments)")
        self.replay = self._make(buffer_size, self.obs_dim, self.action_dim, **kwargs)
        self.added = 0  # transitions added (all envs)
        self.next_keys: np.ndarray | None = None  # set by AN2N before each add
        self.last_index = self.last_from_key = self.last_weights = None

    def _make(self, capacity: int, obs_dim: int, act_dim: int) -> Any:
        raise NotImplementedError

    def start_learning(self, learning_starts: int, total_timesteps: int) -> None:
        """Called by ermrl's SB3 algorithms when learn() begins (PER's beta schedule)."""

    # -- SB3's interface -------------------------------------------------------------------------
    @property
    def progress(self) -> float:
        if self._progress is not None:
            return self._progress
        t = self.total_timesteps
        if t == LEARN and self.needs_progress:
            raise ValueError(f"{type(self).__name__}: total_timesteps={LEARN!r}, but nothing told "
                             "it learn()'s T: add callback=ermrl.sb3.schedule.LearnSchedule()")
        return min(self.added / t, 1.0) if t and t != LEARN else 0.0

    @progress.setter
    def progress(self, value: float) -> None:
        self._progress = float(value)

    def size(self) -> int:
        return len(self.replay)

    def reset(self) -> None:
        raise NotImplementedError(f"{type(self).__name__} cannot be emptied: build a new one")

    def add(self, obs: np.ndarray, next_obs: np.ndarray, action: np.ndarray, reward: np.ndarray,
            done: np.ndarray, infos: list[dict[str, Any]]) -> None:
        n = self.n_envs
        obs, next_obs = (np.asarray(x, np.float32).reshape(n, self.obs_dim) for x in (obs, next_obs))
        action = np.asarray(action, np.float32).reshape(n, self.action_dim)
        reward, done = np.asarray(reward).reshape(n), np.asarray(done).reshape(n)
        keys, self.next_keys = self.next_keys, None
        for i in range(n):
            # A time limit is not a terminal: store terminated = False and bootstrap through it.
            cut = self.handle_timeout_termination and infos[i].get("TimeLimit.truncated", False)
            key = bool(keys[i]) if keys is not None else bool(infos[i].get("erm_key", False))
            self.replay.add(Transition(obs[i], action[i], float(reward[i]), next_obs[i],
                                       bool(done[i]) and not cut, key))
            self.on_add(bool(done[i]))
        self.added += n
        self.pos = (self.pos + 1) % self.buffer_size  # SB3's per-env cursor, for its own checks
        self.full = self.full or self.pos == 0

    def on_add(self, episode_end: bool) -> None:
        """After each transition (ERE's episodic phases)."""

    def sample(self, batch_size: int, env: Any = None) -> ReplayBufferSamples:  # type: ignore[override]
        if len(self.replay) == 0:
            raise ValueError(f"{type(self).__name__} is empty: nothing to sample")
        s = self.replay.sample(batch_size, self.rng, self.progress)
        self.replay.train_row()  # SB3 logs no train.csv: the replay's window is dropped
        self.last_index, self.last_from_key = s.index, s.from_key
        # len(reward), not batch_size: CER's total="bs+1" gives one row more than asked for
        b, shape = s.batch, (len(s.batch.reward), *self.obs_shape)
        self.last_weights = None if b.weight is None else self.to_torch(b.weight[:, None])
        obs = self._normalize_obs(b.obs.reshape(shape), env)
        next_obs = self._normalize_obs(b.next_obs.reshape(shape), env)
        reward = self._normalize_reward(b.reward[:, None], env)
        data = (obs, b.action, next_obs, b.terminated[:, None], reward)
        return ReplayBufferSamples(*(self.to_torch(np.asarray(x, np.float32)) for x in data))

    def update_priorities(self, td_abs: np.ndarray) -> None:
        """|TD error| of the rows of the latest `sample` (max over the critics)."""
        self.replay.update_priorities(self.last_index, np.asarray(td_abs, np.float64))

    def _get_samples(self, batch_inds: np.ndarray, env: Any = None) -> ReplayBufferSamples:
        raise NotImplementedError("ermrl's buffers sample through sample()")


class LinearReplayBuffer(ErmrlReplayBuffer):
    """One buffer, recency-weighted: P(rank r from the newest) = (2n - 2r - 1) / n^2."""

    def _make(self, capacity: int, obs_dim: int, act_dim: int) -> Any:
        return SingleReplay(Storage(capacity, obs_dim, act_dim),
                            sampler("linear", capacity, ReplaySettings()))


class ERMReplayBuffer(ErmrlReplayBuffer):
    """ERM: key and non-key buffers, min(0.4 - 0.2 t/T, 50 t/T) of each batch from the key one,
    linear sampling inside each (`erm=` an ERMConfig or a dict of its fields)."""

    needs_progress = True

    def _make(self, capacity: int, obs_dim: int, act_dim: int, erm: Any = None) -> Any:
        self.erm = _config(ERMConfig, erm)
        if self.erm.within_buffer in ("per", "lap"):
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

    needs_progress = True
    needs_algorithm = PRIORITISED_ALGOS
    critic_loss = "weighted_mse"

    def _make(self, capacity: int, obs_dim: int, act_dim: int, per: Any = None) -> Any:
        self.per = _config(PERConfig, per)  # beta's schedule is set again by start_learning
        return SingleReplay(Storage(capacity, obs_dim, act_dim),
                            sampler("per", capacity, ReplaySettings(per=self.per)))

    def start_learning(self, learning_starts: int, total_timesteps: int) -> None:
        """beta0 at the first update, beta_end at the last, as in ermrl's loop."""
        p = self.per
        self.replay.sampler.beta = annealed_beta(p.beta0, p.beta_end, learning_starts / total_timesteps)


class LAPReplayBuffer(ErmrlReplayBuffer):
    """LAP (Fujimoto et al. 2020): leaves max(|delta|, 1)^alpha, no weights; the algorithm uses
    the Huber loss with threshold `min_priority`."""

    needs_algorithm = PRIORITISED_ALGOS
    critic_loss = "huber"

    def _make(self, capacity: int, obs_dim: int, act_dim: int, lap: Any = None) -> Any:
        c = self.lap = _config(LAPConfig, lap)
        self.kappa = c.min_priority
        return SingleReplay(Storage(capacity, obs_dim, act_dim),
                            sampler("lap", capacity, ReplaySettings(lap=c)))


class EREReplayBuffer(ErmrlReplayBuffer):
    """ERE (Wang & Ross 2019): uniform over the c_k newest transitions, c_k shrinking over a
    phase of updates. mode='per_step' (the default here, for SB3's train_freq=1) or 'episodic'
    (the paper: use train_freq=(1, "episode"), gradient_steps=-1, one env)."""

    needs_progress = True

    def _make(self, capacity: int, obs_dim: int, act_dim: int, ere: Any = None) -> Any:
        c = self.ere = _config(EREConfig, {"mode": "per_step"} if ere is None else ere)
        if c.mode == "episodic" and self.n_envs > 1:
            raise ValueError("EREReplayBuffer's episodic mode needs one env (its phases follow "
                             "one episode): use ere=dict(mode='per_step') with n_envs > 1")
        self.episode_steps = 0
        return EREReplay(Storage(capacity, obs_dim, act_dim), c)

    def on_add(self, episode_end: bool) -> None:
        self.episode_steps += 1
        if episode_end and self.ere.mode == "episodic":
            self.replay.start_phase(self.episode_steps)
            self.episode_steps = 0


class CERReplayBuffer(ErmrlReplayBuffer):
    """CER (Zhang & Sutton 2017): the newest transition joins every batch; the rest uniform or
    linear (cer=dict(base='linear'))."""

    def _make(self, capacity: int, obs_dim: int, act_dim: int, cer: Any = None) -> Any:
        c = self.cer = _config(CERConfig, cer)
        if c.base == "per":
            raise ValueError("CERReplayBuffer: base='per' is not offered for SB3; use "
                             "base='uniform' or 'linear'")
        return CombinedReplay(SingleReplay(Storage(capacity, obs_dim, act_dim),
                                           sampler(c.base, capacity, ReplaySettings(cer=c))),
                              extra=c.total == "bs+1")


BUFFERS = {"linear": LinearReplayBuffer, "erm": ERMReplayBuffer, "per": PrioritizedReplayBuffer,
           "lap": LAPReplayBuffer, "ere": EREReplayBuffer, "cer": CERReplayBuffer}
