"""DDPG: Lillicrap et al., "Continuous control with deep reinforcement learning", ICLR 2016,
https://arxiv.org/abs/1509.02971, in the form of the ERM paper (Alg. 2, corrected; docs/method.md §7).

Where this deviates from the paper:
1. The ERM paper's settings, not the DDPG paper's: 2x256 ReLU for actor and critic with the action
   entering at the input, Adam lr 1e-3 for both, no weight decay, batch 100, tau 0.005
   (the same as Fujimoto's "OurDDPG").
2. Gaussian exploration noise (explore.py) instead of Ornstein-Uhlenbeck.
3. Actions live in [-1, 1] (envs.py rescales); `terminated` only stops bootstrapping.
"""

from __future__ import annotations

from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import optax

from ermrl.algos.common import (
    Agent,
    LearnerSettings,
    adam_step,
    bundle,
    copy_tree,
    make_td_loss,
    soft_update,
    td_abs,
    td_target,
)
from ermrl.algos.networks import Actor, Critic, forward
from ermrl.algos.spec import AlgoSpec


class DDPGState(flax.struct.PyTreeNode):
    actor: Any
    critic: Any
    actor_target: Any
    critic_target: Any
    actor_opt: Any
    critic_opt: Any
    key: jax.Array


def make(cfg: LearnerSettings, obs_dim: int, act_dim: int) -> Agent:
    actor, critic = Actor(cfg.hidden_sizes, act_dim), Critic(cfg.hidden_sizes, n=1)
    opt = optax.adam(cfg.lr)
    loss = make_td_loss(cfg)

    def init(key: jax.Array) -> DDPGState:
        k_actor, k_critic, key = jax.random.split(key, 3)
        obs, act = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
        pa, pc = actor.init(k_actor, obs), critic.init(k_critic, obs, act)
        return DDPGState(pa, pc, copy_tree(pa), copy_tree(pc), opt.init(pa), opt.init(pc), key)

    def update(s: DDPGState, b: Any) -> tuple[DDPGState, dict, jax.Array]:
        # y = r + gamma * not_done * Q'(s', mu'(s')), gamma^n' for n-step rows
        q_next = critic.values(s.critic_target, b.next_obs, forward(actor, s.actor_target, b.next_obs))
        y = td_target(b.reward, b.terminated, q_next[0], cfg.gamma, b.discount)

        def critic_loss(p: Any) -> tuple[jax.Array, jax.Array]:
            q = critic.values(p, b.obs, b.action)
            return loss(q, y, b.weight), q

        (lc, q), g = jax.value_and_grad(critic_loss, has_aux=True)(s.critic)
        pc, critic_opt = adam_step(opt, g, s.critic_opt, s.critic)

        def actor_loss(p: Any) -> jax.Array:
            return -critic.values(pc, b.obs, forward(actor, p, b.obs))[0].mean()

        la, ga = jax.value_and_grad(actor_loss)(s.actor)
        pa, actor_opt = adam_step(opt, ga, s.actor_opt, s.actor)
        new = DDPGState(pa, pc, soft_update(s.actor_target, pa, cfg.tau),
                        soft_update(s.critic_target, pc, cfg.tau), actor_opt, critic_opt, s.key)
        return new, {"critic_loss": lc, "actor_loss": la, "q_mean": q.mean()}, td_abs(q, y)

    def act(pa: Any, obs: jax.Array) -> jax.Array:
        return forward(actor, pa, obs)

    def behaviour(pa: Any, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        mu = forward(actor, pa, obs)
        return mu, jnp.zeros_like(mu)

    def q(pc: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        return critic.values(pc, obs, action)[0]

    return bundle("ddpg", False, init, update, act, behaviour, q, lambda s: s.actor,
                  lambda s: s.critic, ("critic_loss", "actor_loss", "q_mean"))


SPEC = AlgoSpec("ddpg", make, group=None, critics=1)
