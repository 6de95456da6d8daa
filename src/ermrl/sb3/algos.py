"""SB3's SAC, TD3 and DDPG with what a replay scheme needs of the algorithm (docs/sb3.md).

AN2N + ERM (ERMSAC, ERMTD3, ERMDDPG): Lin et al., "Experience Replay More When It's a Key
Transition" (the paper in shared/paper), read as ermrl's spec reads it, with ermrl's own
explorer (`ermrl.explore.AN2N`), dilemma memory and evaluation.
PER/LAP (PERSAC, PERTD3, PERDDPG): importance weights in the critic loss (PER) or LAP's Huber
loss, and priorities from the TD errors, as ermrl's own algorithms do.

Where these deviate from SB3's classes:
1. AN2N replaces `action_noise` (refused if given) and SAC's plain policy sample; gSDE and
   VecNormalize are refused (the evaluation env AN2N learns from is not normalised).
2. Every `eval_every` steps `eval_episodes` deterministic episodes run on a separate env (the
   paper's protocol; `eval_env=`, else a copy of the training env from its spec, seed + 100);
   their lowest-scored states join the dilemma memory. Their mean return is logged as
   `an2n/eval_return`. These steps do not count toward `total_timesteps`.
3. PER's and LAP's train() are SB3's, with the critic loss replaced; nothing else changes.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import DDPG, SAC, TD3
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.common.vec_env import VecEnv

from ermrl.core.config import AN2NConfig, ERMConfig
from ermrl.explore import AN2N
from ermrl.sb3.buffers import ERMReplayBuffer, ErmrlReplayBuffer, PrioritizedReplayBuffer, _config
from ermrl.training.evaluate import episode_returns, evaluate


class _Ermrl:
    """What every ermrl.sb3 algorithm does for ermrl's buffers: picks its default one, names
    itself to them (with what it serves), tells them t/T before each update and the schedule
    when learn() begins."""

    default_buffer: type[ErmrlReplayBuffer]
    serves: ClassVar[dict[str, Any]] = {}  # more constructor arguments for ermrl's buffers

    def __init__(self, policy: Any, env: Any, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("replay_buffer_class", self.default_buffer)
        super().__init__(policy, env, *args, **kwargs)

    def _setup_model(self) -> None:
        cls = self.replay_buffer_class
        if cls is not None and issubclass(cls, ErmrlReplayBuffer):
            self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, **self.serves,
                                         "algorithm": type(self).__name__}
        super()._setup_model()

    def learn(self, total_timesteps: int, *args: Any, **kwargs: Any) -> Any:
        # SB3's TD3/SAC/DDPG name their TensorBoard run after themselves ("TD3_1"); ours are
        # named after their own class, unless the caller names it (tb_log_name is learn's
        # fourth parameter).
        if len(args) < 3:
            kwargs.setdefault("tb_log_name", type(self).__name__)
        return super().learn(total_timesteps, *args, **kwargs)

    def _setup_learn(self, total_timesteps: int, *args: Any, **kwargs: Any) -> Any:
        out = super()._setup_learn(total_timesteps, *args, **kwargs)
        if isinstance(self.replay_buffer, ErmrlReplayBuffer):
            self.replay_buffer.start_learning(self.learning_starts, self._total_timesteps)
        return out

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        if isinstance(self.replay_buffer, ErmrlReplayBuffer):
            self.replay_buffer.progress = 1.0 - self._current_progress_remaining
        super().train(gradient_steps, batch_size)


class _AN2N(_Ermrl):
    """AN2N exploration and ERM's key flags, over any SB3 off-policy actor-critic."""

    stochastic = False  # SAC: scale the behaviour spread; TD3/DDPG: noise on noise
    default_buffer = ERMReplayBuffer

    def __init__(self, policy: Any, env: Any, *args: Any, an2n: AN2NConfig | dict | None = None,
                 eval_env: gym.Env | str | None = None, eval_every: int = 4000,
                 eval_episodes: int = 10, **kwargs: Any) -> None:
        if isinstance(eval_env, VecEnv):
            raise ValueError("eval_env must be one gymnasium env (or an env id), not a VecEnv")
        if eval_every <= 0 or eval_episodes <= 0:
            raise ValueError("eval_every and eval_episodes must be positive "
                             f"(got {eval_every}, {eval_episodes})")
        self.an2n = _config(AN2NConfig, an2n)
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
            raise ValueError(f"{name} explores with AN2N (an2n=...): leave action_noise unset")
        if getattr(self, "use_sde", False):
            raise ValueError(f"{name} scales SAC's own spread; gSDE (use_sde=True) is not supported")
        if self._vec_normalize_env is not None:
            raise ValueError(f"{name} does not support VecNormalize: its evaluation env, where "
                             "dilemma states come from, is not normalised")
        if self.env is not None and self.eval_env is None and self.env.get_attr("spec")[0] is None:
            raise ValueError(f"{name} needs eval_env= (a gymnasium env or id): the training env "
                             "has no spec to copy")
        super()._setup_model()
        if self.explorer is None:  # a loaded model keeps its memory and gate
            erm = getattr(self.replay_buffer, "erm", ERMConfig())
            self.explorer = AN2N(self.an2n, erm, int(np.prod(self.observation_space.shape)),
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
        if self.num_timesteps < learning_starts:  # random warm-up, never key (spec A12)
            self._keys = np.zeros(n_envs, bool)
            return super()._sample_action(learning_starts, action_noise, n_envs)
        loc, scale = self._behaviour(self._last_obs)
        progress = self.num_timesteps / self._total_timesteps
        flat = np.asarray(self._last_obs).reshape(n_envs, -1)
        out = [self.explorer(flat[i], loc[i], scale[i], self.explorer_rng, progress)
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
            e = self.eval_env
            env = gym.make(e) if isinstance(e, str) else e
            if env is None:  # the training env again, less the wrappers gym cannot rebuild (Monitor)
                spec = self.env.get_attr("spec")[0]
                keep = tuple(w for w in spec.additional_wrappers if w.kwargs is not None)
                env = gym.make(dataclasses.replace(spec, additional_wrappers=keep))
            env.reset(seed=(self.seed or 0) + 100)
            self._an2n_env = env
        return self._an2n_env

    def _q(self, states: np.ndarray, scaled_actions: np.ndarray) -> np.ndarray:
        """min over the critics of Q(s, a)."""
        with th.no_grad():
            s = th.as_tensor(np.asarray(states, np.float32), device=self.device)
            a = th.as_tensor(np.asarray(scaled_actions, np.float32), device=self.device)
            return th.cat(self.critic(s, a), dim=1).min(dim=1).values.cpu().numpy()

    def _greedy(self, states: np.ndarray) -> np.ndarray:
        with th.no_grad():
            s = th.as_tensor(np.asarray(states, np.float32), device=self.device)
            return self.policy._predict(s, deterministic=True).cpu().numpy()

    def observe_evaluation(self) -> None:
        """One evaluation round: its lowest-scored states join the dilemma memory."""
        episodes = evaluate(self._evaluation_env(),
                            lambda o: self.predict(o, deterministic=True)[0], self.eval_episodes)
        scale = self.policy.scale_action
        self.explorer.observe_evaluation(
            episodes, lambda s: self._q(s, self._greedy(s)),
            lambda s, a: self._q(s, scale(np.asarray(a))))
        self.logger.record("an2n/eval_return", float(np.mean(episode_returns(episodes))))
        self.logger.record("an2n/dilemma_size", len(self.explorer.memory))
        row = self.explorer.train_row(self._steps_made)  # drains the explorer's window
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


# -- prioritised replay ----------------------------------------------------------------------------
def prioritised_critic_loss(buffer: Any, current_q: tuple[th.Tensor, ...], target_q: th.Tensor,
                            ) -> th.Tensor:
    """Sum over critics of the batch mean of w * d^2 (PER) or Huber(d) (LAP), d = Q - y; sends
    max over the critics of |d| back to the buffer as the new priorities."""
    d = th.cat([q - target_q for q in current_q], dim=1)  # (batch, critics)
    buffer.update_priorities(d.detach().abs().max(dim=1).values.cpu().numpy())
    if buffer.critic_loss == "huber":
        k, a = buffer.kappa, d.abs()
        per_row = th.where(a <= k, 0.5 * d**2, k * (a - 0.5 * k))
    else:
        per_row = d**2 if buffer.last_weights is None else buffer.last_weights * d**2
    return per_row.mean(dim=0).sum()


class _Prioritised(_Ermrl):
    default_buffer = PrioritizedReplayBuffer
    # it applies the weights and sends back the TD errors
    serves: ClassVar[dict[str, Any]] = {"priorities": True}

    def _setup_model(self) -> None:
        super()._setup_model()
        if not hasattr(self.replay_buffer, "critic_loss"):
            raise ValueError(f"{type(self).__name__} needs a prioritised buffer: "
                             "PrioritizedReplayBuffer or LAPReplayBuffer (ermrl.sb3)")


class _PrioritisedTD3(_Prioritised):
    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """SB3's TD3.train with `prioritised_critic_loss` (n-step discounts are not offered)."""
        self.replay_buffer.progress = 1.0 - self._current_progress_remaining
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        actor_losses, critic_losses = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            with th.no_grad():
                noise = data.actions.clone().data.normal_(0, self.target_policy_noise)
                noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
                next_a = (self.actor_target(data.next_observations) + noise).clamp(-1, 1)
                next_q = th.cat(self.critic_target(data.next_observations, next_a), dim=1)
                next_q = next_q.min(dim=1, keepdim=True).values
                y = data.rewards + (1 - data.dones) * self.gamma * next_q
            loss = prioritised_critic_loss(self.replay_buffer,
                                           self.critic(data.observations, data.actions), y)
            critic_losses.append(loss.item())
            self.critic.optimizer.zero_grad()
            loss.backward()
            self.critic.optimizer.step()
            if self._n_updates % self.policy_delay == 0:
                actor_loss = -self.critic.q1_forward(data.observations,
                                                     self.actor(data.observations)).mean()
                actor_losses.append(actor_loss.item())
                self.actor.optimizer.zero_grad()
                actor_loss.backward()
                self.actor.optimizer.step()
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
                polyak_update(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target, 1.0)
                polyak_update(self.actor_batch_norm_stats, self.actor_batch_norm_stats_target, 1.0)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if actor_losses:
            self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))


class PERTD3(_PrioritisedTD3, TD3):
    """TD3 with PrioritizedReplayBuffer (the default) or LAPReplayBuffer."""


class PERDDPG(_PrioritisedTD3, DDPG):
    """DDPG with PrioritizedReplayBuffer (the default) or LAPReplayBuffer."""


class PERSAC(_Prioritised, SAC):
    """SAC with PrioritizedReplayBuffer (the default) or LAPReplayBuffer."""

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """SB3's SAC.train with `prioritised_critic_loss` (halved, as SB3 halves its MSE)."""
        self.replay_buffer.progress = 1.0 - self._current_progress_remaining
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        ent_coefs, actor_losses, critic_losses = [], [], []
        for step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            actions_pi, log_prob = self.actor.action_log_prob(data.observations)
            log_prob = log_prob.reshape(-1, 1)
            if self.ent_coef_optimizer is not None:
                ent_coef = th.exp(self.log_ent_coef.detach())
                ent_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
                self.ent_coef_optimizer.zero_grad()
                ent_loss.backward()
                self.ent_coef_optimizer.step()
            else:
                ent_coef = self.ent_coef_tensor
            ent_coefs.append(ent_coef.item())
            with th.no_grad():
                next_a, next_logp = self.actor.action_log_prob(data.next_observations)
                next_q = th.cat(self.critic_target(data.next_observations, next_a), dim=1)
                next_q = next_q.min(dim=1, keepdim=True).values - ent_coef * next_logp.reshape(-1, 1)
                y = data.rewards + (1 - data.dones) * self.gamma * next_q
            loss = 0.5 * prioritised_critic_loss(self.replay_buffer,
                                                 self.critic(data.observations, data.actions), y)
            critic_losses.append(loss.item())
            self.critic.optimizer.zero_grad()
            loss.backward()
            self.critic.optimizer.step()
            q_pi = th.cat(self.critic(data.observations, actions_pi), dim=1)
            actor_loss = (ent_coef * log_prob - q_pi.min(dim=1, keepdim=True).values).mean()
            actor_losses.append(actor_loss.item())
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(ent_coefs))
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
