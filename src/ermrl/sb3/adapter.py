"""The adapter under every ermrl.sb3 buffer: ermrl's replays behind Stable-Baselines3's
replay-buffer interface (docs/sb3.md; the six schemes are in buffers.py).

A buffer takes SB3's constructor arguments, stores what SB3's `_store_transition` hands it, and
returns SB3's `ReplayBufferSamples` (torch tensors on the model's device); sbx's algorithms take
the same classes. What a buffer cannot know by itself comes from outside:

- progress t/T (ERM's key fraction, PER's beta, ERE's eta): set by ermrl's SB3 algorithms
  before each update, or counted from `total_timesteps=` with any other algorithm;
- key flags (ERM): routed by `ERMTD3`/`ERMSAC`/`ERMDDPG` from AN2N, or read from
  `info["erm_key"]` where an env wrapper marks key transitions itself;
- importance weights and TD errors (PER, LAP): only `PERTD3`/`PERSAC`/`PERDDPG` use them, so
  these buffers refuse to be built by any other algorithm;
- the algorithm's batch size: read off the algorithm that builds or samples the buffer (sbx
  asks for all of train()'s mini-batches in one call), and its gamma, for n-step returns
  (`n_steps=`, SB3's NStepReplayBuffer's semantics: replay/nstep.py folds each env's steps
  and the samples carry SB3's `discounts`).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from ermrl.core.types import Batch, Sample, Transition
from ermrl.replay import NStep
from ermrl.sb3.options import buffer_settings, n_step_gamma

PRIORITIZED_ALGOS = "ermrl.sb3.PERTD3, PERSAC or PERDDPG"
LEARN = "learn"  # total_timesteps=LEARN: learn()'s T, told by ermrl.sb3.schedule.LearnSchedule


def _algorithm_of(frame: Any, depth: int = 4) -> BaseAlgorithm | None:
    """The SB3/sbx algorithm running in `frame` or one of its callers, if any: the one building
    a buffer (its _setup_model) or sampling from it (its train). A buffer is handed neither the
    algorithm nor its batch size, and sbx asks for all of train()'s mini-batches at once."""
    for _ in range(depth):
        if frame is None:
            return None
        if isinstance(me := frame.f_locals.get("self"), BaseAlgorithm):
            return me
        frame = frame.f_back
    return None


def _from_sbx(algorithm: Any) -> bool:
    return type(algorithm).__module__.split(".")[0] == "sbx"


class ErmrlReplayBuffer(ReplayBuffer):
    """The shared adapter. Subclasses say which ermrl replay they build (`_make`) and from which
    settings group (`group`).

    It subclasses SB3's `ReplayBuffer` because SB3's `load_replay_buffer` asserts that type, but
    it does not run that class's constructor, which would allocate SB3's own arrays."""

    kind = "linear"  # RunConfig.replay: whose checks its options go through
    group: tuple[str, type] | None = None  # its settings group: (option name, config class)
    group_defaults: ClassVar[dict[str, Any]] = {}  # where ermrl.sb3's differ from ermrl's
    needs_progress = False  # does sampling depend on t/T?
    needs_algorithm: str | None = None  # which algorithms can serve it (None: any)
    nstep: list[NStep] | None = None  # n_steps > 1: each env's own (a class default too, so that
    # a buffer pickled before the attribute existed loads with it)

    def __init__(
        self, buffer_size: int, observation_space: spaces.Space, action_space: spaces.Space,
        device: th.device | str = "auto", n_envs: int = 1, optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True, *, total_timesteps: int | str | None = None,
        seed: int | None = None, algorithm: str | None = None, priorities: bool = False,
        n_steps: int = 1, gamma: float | None = None, **kwargs: Any,
    ) -> None:
        name = type(self).__name__
        builder = _algorithm_of(sys._getframe(1))
        settings = self.checked_options(dict(kwargs, total_timesteps=total_timesteps, seed=seed,
                                             n_steps=n_steps, gamma=gamma),
                                        batch_size=getattr(builder, "batch_size", None))
        self.n_steps, self.gamma = n_steps, n_step_gamma(name, n_steps, gamma, builder)
        if not isinstance(observation_space, spaces.Box):
            raise ValueError(f"{name} needs a Box observation space, got {observation_space}; "
                             "flatten Dict observations (gymnasium's FlattenObservation)")
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"{name} serves continuous actions (a Box), got {action_space}")
        if optimize_memory_usage:
            raise ValueError(f"{name} already stores each observation once, exactly across "
                             "episode ends: leave optimize_memory_usage=False")
        if self.needs_algorithm and not priorities and _from_sbx(builder):
            raise ValueError(f"{name} cannot serve sbx's {type(builder).__name__}: sbx has no "
                             "weighted-loss counterpart of PERTD3/PERSAC/PERDDPG (none of its "
                             "algorithms applies importance weights or LAP's Huber loss and "
                             f"sends back TD errors); use SB3's torch classes {self.needs_algorithm}")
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
        self.replay = self._make(buffer_size, self.obs_dim, self.action_dim, **settings)
        self.nstep = [NStep(n_steps, self.gamma) for _ in range(n_envs)] if n_steps > 1 else None
        self.added = 0  # transitions added (all envs)
        self.next_keys: np.ndarray | None = None  # set by AN2N before each add
        # the latest batch's slots, key flags and importance weights (PER's train() reads them)
        self.last_index: np.ndarray | None = None
        self.last_from_key: np.ndarray | None = None
        self.last_weights: th.Tensor | None = None

    @classmethod
    def checked_options(cls, options: dict[str, Any], batch_size: int | None = None,
                        ) -> dict[str, Any]:
        """This buffer's own options, refused as `ermrl train` refuses its flags, before
        anything is allocated; returns its settings group, built, for `_make`."""
        return buffer_settings(cls.__name__, cls.kind, cls.group, cls.group_defaults, options,
                               batch_size)

    # (capacity, obs_dim, act_dim, **its settings group) -> the ermrl replay; each subclass's
    # method names its own group's keyword, so the base declares only that it is callable
    _make: Callable[..., Any]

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
        return min(self.added / t, 1.0) if isinstance(t, int) and t > 0 else 0.0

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
            tr = Transition(obs[i], action[i], float(reward[i]), next_obs[i],
                            bool(done[i]) and not cut, key, bool(done[i]) and cut)
            for ready in [tr] if self.nstep is None else self.nstep[i].push(tr):
                self.replay.add(ready)
            self.on_add(bool(done[i]))
        self.added += n
        self.pos = (self.pos + 1) % self.buffer_size  # SB3's per-env cursor, for its own checks
        self.full = self.full or self.pos == 0

    def on_add(self, episode_end: bool) -> None:
        """After each transition (ERE's episodic phases)."""

    def sample(self, batch_size: int, env: Any = None) -> ReplayBufferSamples:
        if len(self.replay) == 0:
            raise ValueError(f"{type(self).__name__} is empty: nothing to sample")
        # the caller: an algorithm's train(), or a subclass's sample() that train() called
        s = self._draw(batch_size, _algorithm_of(sys._getframe(1), depth=2))
        self.last_index, self.last_from_key = s.slots, s.from_key
        # len(reward), not batch_size: CER's total="bs+1" gives one row more than asked for
        b, shape = s.batch, (len(s.batch.reward), *self.obs_shape)
        self.last_weights = None if b.weight is None else self.to_torch(b.weight[:, None])
        obs = self._normalize_obs(b.obs.reshape(shape), env)
        next_obs = self._normalize_obs(b.next_obs.reshape(shape), env)
        reward = self._normalize_reward(b.reward[:, None], env)
        data = (obs, b.action, next_obs, b.terminated[:, None], reward)
        # n-step: SB3's algorithms bootstrap with `discounts` in place of their gamma
        o, a, no, d, r = (self.to_torch(np.asarray(x, np.float32)) for x in data)
        return ReplayBufferSamples(o, a, no, d, r,
                                   None if b.discount is None else self.to_torch(b.discount[:, None]))

    def _draw(self, n: int, algorithm: BaseAlgorithm | None) -> Sample:
        """One mini-batch per update. SB3 asks for each update's batch_size rows; sbx asks once
        for gradient_steps x batch_size and slices them in order, so those are drawn as that
        many batches of batch_size: CER's newest row ends each one, ERE's window moves and ERM
        puts its key rows in each, as they would for separate updates."""
        size = getattr(algorithm, "batch_size", 0) or n
        updates = n // size if n > size and n % size == 0 else 1
        parts = []
        for _ in range(updates):
            parts.append(self.replay.sample(n // updates, self.rng, self.progress))
            self.replay.train_row()  # SB3 logs no train.csv: the replay's window is dropped
        if updates == 1:
            return parts[0]
        return Sample(Batch.concat([p.batch for p in parts]), np.concatenate([p.slots for p in parts]),
                      np.concatenate([p.from_key for p in parts]))

    def update_priorities(self, td_abs: np.ndarray) -> None:
        """|TD error| of the rows of the latest `sample` (max over the critics)."""
        self.replay.update_priorities(self.last_index, np.asarray(td_abs, np.float64))

    def _get_samples(self, batch_inds: np.ndarray, env: Any = None) -> ReplayBufferSamples:
        raise NotImplementedError("ermrl's buffers sample through sample()")
