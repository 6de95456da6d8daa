"""SAC: Haarnoja et al., "Soft Actor-Critic Algorithms and Applications", 2018,
https://arxiv.org/abs/1812.05905 (v2: twin critics, learned temperature; docs/method.md §7).

Where this deviates from the paper or common implementations:
1. The ERM paper's unified settings: lr 1e-3 (actor, critics and temperature) and batch 100,
   where SAC uses 3e-4 and 256.
2. The temperature loss is -log(alpha) * (log pi + H_target), as in SB3, initial
   alpha 1; target entropy -dim(A).
3. One update per step runs critic, then actor (against the just-updated critics), then
   temperature (with the actor step's log pi), then the soft target update; no target actor.
4. The twin critics are one vmapped network. Actions live in [-1, 1] (envs.py rescales).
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
from ermrl.algos.networks import Critic, GaussianActor, forward, squashed_log_prob
from ermrl.algos.spec import AlgoSpec


class SACState(flax.struct.PyTreeNode):
    actor: Any
    critic: Any
    critic_target: Any
    log_alpha: jax.Array
    actor_opt: Any
    critic_opt: Any
    alpha_opt: Any
    key: jax.Array


def sample_action(mean: jax.Array, log_std: jax.Array, key: jax.Array
                  ) -> tuple[jax.Array, jax.Array]:
    """Reparameterised tanh-Gaussian sample and its log-probability."""
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
    return jnp.tanh(u), squashed_log_prob(u, mean, log_std)


def soft_target(reward: jax.Array, terminated: jax.Array, q_next: jax.Array, logp_next: jax.Array,
                alpha: jax.Array, gamma: float, discount: jax.Array | None = None) -> jax.Array:
    """y = r + gamma * not_done * (min_j Q'_j(s', a') - alpha * log pi(a'|s')); an n-step row's
    gamma^n' in place of gamma."""
    return td_target(reward, terminated, q_next.min(axis=0) - alpha * logp_next, gamma, discount)


def make(cfg: LearnerSettings, obs_dim: int, act_dim: int) -> Agent:
    c = cfg.sac
    actor = GaussianActor(cfg.hidden_sizes, act_dim, c.log_std_min, c.log_std_max)
    critic = Critic(cfg.hidden_sizes, n=2)
    opt = optax.adam(cfg.lr)
    loss = make_td_loss(cfg)
    target_entropy = -float(act_dim) if c.target_entropy is None else c.target_entropy
    auto = c.alpha is None

    def init(key: jax.Array) -> SACState:
        k_actor, k_critic, key = jax.random.split(key, 3)
        obs, act = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
        pa, pc = actor.init(k_actor, obs), critic.init(k_critic, obs, act)
        log_alpha = jnp.log(jnp.float32(c.init_alpha if c.alpha is None else max(c.alpha, 1e-30)))
        return SACState(pa, pc, copy_tree(pc), log_alpha, opt.init(pa), opt.init(pc),
                        opt.init(log_alpha), key)

    def update(s: SACState, b: Any) -> tuple[SACState, dict, jax.Array]:
        key, k_next, k_pi = jax.random.split(s.key, 3)
        alpha = jnp.exp(s.log_alpha) if auto else jnp.float32(c.alpha)
        mean_next, log_std_next = forward(actor, s.actor, b.next_obs)
        a_next, logp_next = sample_action(mean_next, log_std_next, k_next)
        q_next = critic.values(s.critic_target, b.next_obs, a_next)
        y = soft_target(b.reward, b.terminated, q_next, logp_next, alpha, cfg.gamma, b.discount)

        def critic_loss(p: Any) -> tuple[jax.Array, jax.Array]:
            q = critic.values(p, b.obs, b.action)
            return loss(q, y, b.weight), q

        (lc, q), g = jax.value_and_grad(critic_loss, has_aux=True)(s.critic)
        pc, critic_opt = adam_step(opt, g, s.critic_opt, s.critic)

        def actor_loss(p: Any) -> tuple[jax.Array, jax.Array]:
            mean, log_std = forward(actor, p, b.obs)
            a, logp = sample_action(mean, log_std, k_pi)
            return jnp.mean(alpha * logp - critic.values(pc, b.obs, a).min(axis=0)), logp

        (la, logp), ga = jax.value_and_grad(actor_loss, has_aux=True)(s.actor)
        pa, actor_opt = adam_step(opt, ga, s.actor_opt, s.actor)

        metrics = {"critic_loss": lc, "actor_loss": la, "q_mean": q.mean(), "alpha": alpha,
                   "entropy": -logp.mean(), "alpha_loss": jnp.float32(jnp.nan)}
        log_alpha, alpha_opt = s.log_alpha, s.alpha_opt
        if auto:  # a fixed alpha has no loss to compute or step to take: NaN in train.csv

            def alpha_loss(log_alpha: jax.Array) -> jax.Array:
                return -jnp.mean(log_alpha * jax.lax.stop_gradient(logp + target_entropy))

            metrics["alpha_loss"], gt = jax.value_and_grad(alpha_loss)(s.log_alpha)
            log_alpha, alpha_opt = adam_step(opt, gt, s.alpha_opt, s.log_alpha)
        new = SACState(pa, pc, soft_update(s.critic_target, pc, cfg.tau), log_alpha, actor_opt,
                       critic_opt, alpha_opt, key)
        return new, metrics, td_abs(q, y)

    def act(pa: Any, obs: jax.Array) -> jax.Array:
        return jnp.tanh(forward(actor, pa, obs)[0])

    def behaviour(pa: Any, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        mean, log_std = forward(actor, pa, obs)
        return mean, jnp.exp(log_std)

    def q(pc: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        return critic.values(pc, obs, action).min(axis=0)

    names = ("critic_loss", "actor_loss", "q_mean", "alpha", "alpha_loss", "entropy")
    return bundle("sac", True, init, update, act, behaviour, q, lambda s: s.actor,
                  lambda s: s.critic, names, () if auto else ("alpha_loss",))


SPEC = AlgoSpec("sac", make, group="sac", critics=2, actor_outputs=2)
