"""TD3: Fujimoto, van Hoof & Meger, "Addressing Function Approximation Error in Actor-Critic
Methods", ICML 2018, https://arxiv.org/abs/1802.09477 (and docs/method.md §7).

Where this deviates from the paper or its reference code:
1. Actions live in [-1, 1] (envs.py rescales), so max_action = 1 in every formula.
2. Lr 1e-3 and batch 100 (the ERM paper's unified settings; TD3's own code uses 3e-4 and 256).
3. The twin critics are one vmapped network (same math as two networks, one matmul each layer).
4. Terminal handling uses `terminated` only; time-limit truncations bootstrap.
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


class TD3State(flax.struct.PyTreeNode):
    actor: Any
    critic: Any
    actor_target: Any
    critic_target: Any
    actor_opt: Any
    critic_opt: Any
    key: jax.Array
    updates: jax.Array  # critic updates so far


def smoothed_target_action(mu_next: jax.Array, key: jax.Array, noise: float,
                           clip: float) -> jax.Array:
    """a' = clip(mu'(s') + clip(N(0, noise^2), -clip, clip), -1, 1): target policy smoothing."""
    eps = jnp.clip(noise * jax.random.normal(key, mu_next.shape), -clip, clip)
    return jnp.clip(mu_next + eps, -1.0, 1.0)


def make(cfg: LearnerSettings, obs_dim: int, act_dim: int) -> Agent:
    actor, critic = Actor(cfg.hidden_sizes, act_dim), Critic(cfg.hidden_sizes, n=2)
    q1 = Critic(cfg.hidden_sizes, n=1)  # the first twin's parameters, sliced, for the actor
    opt = optax.adam(cfg.lr)
    loss = make_td_loss(cfg)
    c = cfg.td3

    def init(key: jax.Array) -> TD3State:
        k_actor, k_critic, key = jax.random.split(key, 3)
        obs, act = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
        pa, pc = actor.init(k_actor, obs), critic.init(k_critic, obs, act)
        return TD3State(pa, pc, copy_tree(pa), copy_tree(pc), opt.init(pa), opt.init(pc), key,
                        jnp.zeros((), jnp.int32))

    def update(s: TD3State, b: Any) -> tuple[TD3State, dict, jax.Array]:
        key, k_noise = jax.random.split(s.key)
        a_next = smoothed_target_action(forward(actor, s.actor_target, b.next_obs), k_noise,
                                        c.target_noise, c.noise_clip)
        # Clipped double Q: the smaller of the twin target critics.
        q_next = critic.values(s.critic_target, b.next_obs, a_next).min(axis=0)
        y = td_target(b.reward, b.terminated, q_next, cfg.gamma, b.discount)

        def critic_loss(p: Any) -> tuple[jax.Array, jax.Array]:
            q = critic.values(p, b.obs, b.action)
            return loss(q, y, b.weight), q

        (lc, q), g = jax.value_and_grad(critic_loss, has_aux=True)(s.critic)
        pc, critic_opt = adam_step(opt, g, s.critic_opt, s.critic)
        updates = s.updates + 1

        def actor_step(_: None) -> tuple[Any, Any, Any, Any, jax.Array]:
            def actor_loss(p: Any) -> jax.Array:  # Q1 alone: the twin is not evaluated
                return -q1.values(first, b.obs, forward(actor, p, b.obs))[0].mean()

            first = jax.tree.map(lambda x: x[:1], pc)

            la, ga = jax.value_and_grad(actor_loss)(s.actor)
            pa, actor_opt = adam_step(opt, ga, s.actor_opt, s.actor)
            return (pa, actor_opt, soft_update(s.actor_target, pa, cfg.tau),
                    soft_update(s.critic_target, pc, cfg.tau), la)

        def skip(_: None) -> tuple[Any, Any, Any, Any, jax.Array]:
            return s.actor, s.actor_opt, s.actor_target, s.critic_target, jnp.float32(jnp.nan)

        # Delayed policy updates: actor and all targets move on every d-th critic update.
        pa, actor_opt, at, ct, la = jax.lax.cond(updates % c.policy_delay == 0, actor_step, skip,
                                                 None)
        new = TD3State(pa, pc, at, ct, actor_opt, critic_opt, key, updates)
        return new, {"critic_loss": lc, "actor_loss": la, "q_mean": q.mean()}, td_abs(q, y)

    def act(pa: Any, obs: jax.Array) -> jax.Array:
        return forward(actor, pa, obs)

    def behaviour(pa: Any, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        mu = forward(actor, pa, obs)
        return mu, jnp.zeros_like(mu)

    def q(pc: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        return critic.values(pc, obs, action).min(axis=0)

    return bundle("td3", False, init, update, act, behaviour, q, lambda s: s.actor,
                  lambda s: s.critic, ("critic_loss", "actor_loss", "q_mean"),
                  skipped_metrics=("actor_loss",))


SPEC = AlgoSpec("td3", make, group="td3", critics=2)
