"""SB3's SAC, TD3 and DDPG for PER and LAP (docs/sb3.md): importance weights in the critic loss
(PER) or LAP's Huber loss, and priorities from the TD errors, as ermrl's own algorithms do.
Their train() is SB3's, with the critic loss replaced; nothing else changes.

SB3's train() computes its loss inline, with no hook to replace it, so the two bodies here are
copies. `COPIED` pins each to the SB3 source it was copied from (a SHA-256 of
`inspect.getsource`); a test fails when the installed SB3's differs, so a new SB3 is read and
the copy brought along before it is used, never drifting unseen.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar, cast

import numpy as np
import torch as th
from stable_baselines3 import DDPG, SAC, TD3
from stable_baselines3.common.utils import polyak_update

from ermrl.sb3.adapter import ErmrlReplayBuffer
from ermrl.sb3.base import _Ermrl
from ermrl.sb3.buffers import PrioritizedReplayBuffer

# SB3 2.9.2's train() bodies that _PrioritizedTD3.train and _PrioritizedSAC.train copy
COPIED = {"TD3.train": "4f3638f813b0efba", "SAC.train": "0ac7abe1c18ba7fe"}


def prioritized_critic_loss(buffer: Any, current_q: tuple[th.Tensor, ...], target_q: th.Tensor,
                            ) -> th.Tensor:
    """Sum over critics of the batch mean of w * d^2 (PER) or Huber(d) (LAP), d = Q - y; sends
    max over the critics of |d| back to the buffer as the new priorities."""
    d = th.cat([q - target_q for q in current_q], dim=1)  # (batch, critics)
    buffer.update_priorities(d.detach().abs().max(dim=1).values.cpu().numpy())
    if buffer.td_loss == "huber":
        k, a = buffer.kappa, d.abs()
        per_row = th.where(a <= k, 0.5 * d**2, k * (a - 0.5 * k))
    else:
        per_row = d**2 if buffer.last_weights is None else buffer.last_weights * d**2
    return per_row.mean(dim=0).sum()


def discount(algorithm: Any, data: Any) -> Any:
    """An n-step sample's gamma^n' (SB3's `discounts`), else the algorithm's gamma, as SB3's own
    train() takes them."""
    return algorithm.gamma if data.discounts is None else data.discounts


class _Prioritized(_Ermrl):
    default_buffer = PrioritizedReplayBuffer
    # it applies the weights and sends back the TD errors
    serves: ClassVar[dict[str, Any]] = {"priorities": True}

    def _setup_model(self) -> None:
        super()._setup_model()
        # SB3's own buffers, and ermrl's that are not prioritized, declare no TD loss
        if getattr(self.replay_buffer, "td_loss", None) is None:
            raise ValueError(f"{type(self).__name__} needs a prioritized buffer: "
                             "PrioritizedReplayBuffer or LAPReplayBuffer (ermrl.sb3)")

    def _ermrl_buffer(self) -> ErmrlReplayBuffer:
        """The buffer train() draws from: ermrl's and prioritized, as _setup_model checked."""
        return cast(ErmrlReplayBuffer, self.replay_buffer)


if TYPE_CHECKING:  # TD3's and DDPG's attributes, which the copied train() body reads
    _TD3 = TD3
else:
    _TD3 = object


class _PrioritizedTD3(_Prioritized, _TD3):
    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """SB3's TD3.train with `prioritized_critic_loss`."""
        buffer = self._ermrl_buffer()
        buffer.progress = 1.0 - self._current_progress_remaining
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        actor_losses, critic_losses = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = buffer.sample(batch_size, env=self._vec_normalize_env)
            with th.no_grad():
                noise = data.actions.clone().data.normal_(0, self.target_policy_noise)
                noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
                next_a = (self.actor_target(data.next_observations) + noise).clamp(-1, 1)
                next_q = th.cat(self.critic_target(data.next_observations, next_a), dim=1)
                next_q = next_q.min(dim=1, keepdim=True).values
                y = data.rewards + (1 - data.dones) * discount(self, data) * next_q
            loss = prioritized_critic_loss(buffer,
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


class PERTD3(_PrioritizedTD3, TD3):
    """TD3 with PrioritizedReplayBuffer (the default) or LAPReplayBuffer."""


class PERDDPG(_PrioritizedTD3, DDPG):
    """DDPG with PrioritizedReplayBuffer (the default) or LAPReplayBuffer."""


class PERSAC(_Prioritized, SAC):
    """SAC with PrioritizedReplayBuffer (the default) or LAPReplayBuffer."""

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """SB3's SAC.train with `prioritized_critic_loss` (halved, as SB3 halves its MSE)."""
        buffer = self._ermrl_buffer()
        buffer.progress = 1.0 - self._current_progress_remaining
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        ent_coefs, actor_losses, critic_losses = [], [], []
        for step in range(gradient_steps):
            data = buffer.sample(batch_size, env=self._vec_normalize_env)
            actions_pi, log_prob = self.actor.action_log_prob(data.observations)
            log_prob = log_prob.reshape(-1, 1)
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:  # as SB3's
                assert isinstance(self.target_entropy, float)  # own train() checks both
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
                y = data.rewards + (1 - data.dones) * discount(self, data) * next_q
            loss = 0.5 * prioritized_critic_loss(buffer,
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
