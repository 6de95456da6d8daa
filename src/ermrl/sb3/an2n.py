"""SB3's SAC, TD3 and DDPG with AN2N exploration and ERM's key flags (docs/sb3.md).

AN2N + ERM (ERMSAC, ERMTD3, ERMDDPG): Lin et al., "Experience Replay More When It's a Key
Transition", read as docs/method.md reads it, with ermrl's own
explorer (`ermrl.explore.AN2N`), dilemma memory and evaluation. Where these deviate from SB3's
classes:
1. AN2N replaces `action_noise` (refused if given) and SAC's plain policy sample; gSDE and
   VecNormalize are refused (the evaluation env AN2N learns from is not normalised).
2. Every `eval_every` steps `eval_episodes` deterministic episodes run on a separate env (the
   paper's protocol; `eval_env=`, else a faithful copy of the training env, seed + 100:
   evalenv.py); their lowest-scored states join the dilemma memory. Their mean return is
   logged as `an2n/eval_return`. These steps do not count toward `total_timesteps`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import DDPG, SAC, TD3

from ermrl.core.config import AN2NConfig, ERMConfig
from ermrl.explore import AN2N
from ermrl.sb3.base import _Ermrl
from ermrl.sb3.buffers import ERMReplayBuffer, ErmrlReplayBuffer
from ermrl.sb3.evalenv import EvalEnv, check_eval_env, evaluation_env
from ermrl.sb3.options import check_like_cli, config_of
from ermrl.training.evaluate import episode_returns, evaluate


class _AN2N(_Ermrl):
    """AN2N exploration and ERM's key flags, over any SB3 off-policy actor-critic."""

    stochastic = False  # SAC: scale the behaviour spread; TD3/DDPG: noise on noise
    default_buffer = ERMReplayBuffer

    def __init__(self, policy: Any, env: Any, *args: Any, an2n: AN2NConfig | dict | None = None,
                 eval_env: EvalEnv = None, eval_every: int = 4000, eval_episodes: int = 10,
                 **kwargs: Any) -> None:
        name = type(self).__name__
        check_eval_env(name, eval_env)
        self.an2n = config_of(name, "an2n", AN2NConfig, an2n)
        check_like_cli(name, explore="an2n", an2n=self.an2n, eval_every=eval_every,
                       eval_episodes=eval_episodes)
        self.eval_env, self.eval_every, self.eval_episodes = eval_env, eval_every, eval_episodes
        self.explorer: AN2N | None = None
        self.explorer_rng: np.random.Generator | None = None
        self._an2n_env: gym.Env | None = None
        self._an2n_rounds, self._steps_made = 0, 0
        self._keys = np.zeros(1, bool)
        super().__init__(policy, env, *args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "eval_env", "_an2n_env"]

    def _setup_model(self) -> None:
        name = type(self).__name__
        if self.action_noise is not None:
            raise ValueError(f"{name} explores with AN2N (an2n=...): leave action_noise unset "
                             "(in an RL Zoo hyperparameter file: no noise_type or noise_std)")
        if getattr(self, "use_sde", False):
            raise ValueError(f"{name} scales SAC's own spread; gSDE (use_sde=True) is not supported")
        if self._vec_normalize_env is not None:
            raise ValueError(f"{name} does not support VecNormalize: its evaluation env, where "
                             "dilemma states come from, is not normalised")
        if self.env is not None or self.eval_env is not None:  # a loaded model may have neither yet
            self._an2n_env = self._evaluation_env()
        super()._setup_model()
        if self.explorer is None:  # a loaded model keeps its memory and gate
            erm = getattr(self.replay_buffer, "erm", ERMConfig())
            obs_shape = self.observation_space.shape or ()  # a Box's: never None
            self.explorer = AN2N(self.an2n, erm, int(np.prod(obs_shape)),
                                 self.stochastic, self.gamma)
            self.explorer_rng = np.random.default_rng(np.random.randint(2**31))

    # -- acting ----------------------------------------------------------------------------------
    def _behaviour(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(loc, scale) in the policy's [-1, 1] space: mu(s) and 0 here, SAC's below."""
        with th.no_grad():
            loc = self.actor(self.policy.obs_to_tensor(obs)[0]).cpu().numpy()
        return loc, np.zeros_like(loc)

    def _sample_action(self, learning_starts: int, action_noise: Any = None, n_envs: int = 1,
                       ) -> tuple[np.ndarray, np.ndarray]:
        if self.num_timesteps < learning_starts:  # random warm-up, never key (docs/method.md §3)
            self._keys = np.zeros(n_envs, bool)
            return super()._sample_action(learning_starts, action_noise, n_envs)
        obs, explorer = np.asarray(self._last_obs), self._explorer()
        loc, scale = self._behaviour(obs)
        progress = self.num_timesteps / self._total_timesteps
        flat = obs.reshape(n_envs, -1)
        out = [explorer(flat[i], loc[i], scale[i], self.explorer_rng, progress)
               for i in range(n_envs)]
        buffer_action = np.stack([a for a, _ in out]).astype(np.float32)
        self._keys = np.array([k for _, k in out])
        return self.policy.unscale_action(buffer_action), buffer_action

    def _store_transition(self, replay_buffer: Any, *args: Any) -> None:
        if isinstance(replay_buffer, ErmrlReplayBuffer):
            replay_buffer.next_keys = self._keys
        self._steps_made += len(self._keys)
        super()._store_transition(replay_buffer, *args)

    # -- the evaluation rounds that fill the dilemma memory ------------------------------------
    def _on_step(self) -> None:
        super()._on_step()
        if self.num_timesteps // self.eval_every > self._an2n_rounds:
            self._an2n_rounds = self.num_timesteps // self.eval_every
            self.observe_evaluation()

    def _evaluation_env(self) -> gym.Env:
        if self._an2n_env is None:
            self._an2n_env = evaluation_env(type(self).__name__, self.eval_env, self.env,
                                            self.observation_space, self.action_space)
            self._an2n_env.reset(seed=(self.seed or 0) + 100)
        return self._an2n_env

    def _explorer(self) -> AN2N:
        """AN2N, which _setup_model made (a model is set up before it steps or evaluates)."""
        assert self.explorer is not None
        return self.explorer

    def _q(self, states: np.ndarray, scaled_actions: np.ndarray) -> np.ndarray:
        """min over the critics of Q(s, a)."""
        with th.no_grad():
            s = th.as_tensor(np.asarray(states, np.float32), device=self.device)
            a = th.as_tensor(np.asarray(scaled_actions, np.float32), device=self.device)
            critic = self.critic  # type: ignore[attr-defined]  # TD3's, DDPG's and SAC's own
            return th.cat(critic(s, a), dim=1).min(dim=1).values.cpu().numpy()

    def _greedy(self, states: np.ndarray) -> np.ndarray:
        with th.no_grad():
            s = th.as_tensor(np.asarray(states, np.float32), device=self.device)
            return self.policy._predict(s, deterministic=True).cpu().numpy()

    def observe_evaluation(self) -> None:
        """One evaluation round: its lowest-scored states join the dilemma memory."""
        episodes = evaluate(self._evaluation_env(),
                            lambda o: self.predict(o, deterministic=True)[0], self.eval_episodes)
        scale, explorer = self.policy.scale_action, self._explorer()
        explorer.observe_evaluation(
            episodes, lambda s: self._q(s, self._greedy(s)),
            lambda s, a: self._q(s, scale(np.asarray(a))))
        self.logger.record("an2n/eval_return", float(np.mean(episode_returns(episodes))))
        self.logger.record("an2n/dilemma_size", len(explorer.memory))
        row = explorer.train_row(self._steps_made)  # drains the explorer's window
        self.logger.record("an2n/key_fraction", row["key_fraction_generated"])
        if "sim_mean" in row:
            self.logger.record("an2n/sim_mean", row["sim_mean"])
        self._steps_made = 0


class ERMTD3(_AN2N, TD3):
    """TD3 with AN2N exploration; with its default ERMReplayBuffer, TD3 + ERM."""


class ERMDDPG(_AN2N, DDPG):
    """DDPG with AN2N exploration; with its default ERMReplayBuffer, DDPG + ERM."""


class ERMSAC(_AN2N, SAC):
    """SAC with AN2N: the behaviour variance x 1.5 in key states, x 0.5 elsewhere (an2n=...)."""

    stochastic = True

    def _behaviour(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with th.no_grad():
            mean, log_std, _ = self.actor.get_action_dist_params(self.policy.obs_to_tensor(obs)[0])
        return mean.cpu().numpy(), log_std.exp().cpu().numpy()
