"""CrossQ: Bhatt, Palenicek, Belousov, Argus, Amiranashvili, Brox & Peters, "CrossQ: Batch
Normalization in Deep Reinforcement Learning for Greater Sample Efficiency and Simplicity",
ICLR 2024, https://arxiv.org/abs/1902.05605 (v4), as an algorithm from outside ermrl:

    PYTHONPATH=examples ermrl train --algo crossq:CROSSQ --env Pendulum-v1 --crossq.critic-width 256

SAC without target networks: the critics are batch-normalised, and (s, a) and (s', a') go
through them as one batch in training mode, so both share the batch statistics; the TD target
takes its Q(s', a') from that same forward pass, detached. docs/extending.md walks through
this file.

Where this deviates from the paper or its reference code (sbx's CrossQ):
1. Batch Normalization (flax's), not Batch Renormalization, and in the critics only: the actor
   is ermrl's plain Gaussian MLP, so the policy exports and deploys with numpy as SAC's does.
2. ermrl's unified settings where they exist (lr 1e-3, batch 100, the actor's 256-256 widths);
   the paper's critic width (2048), policy delay (3) and Adam b1 (0.5) are this file's settings
   group, `--crossq.*`; the temperature starts at 1 and aims at -dim(A), as ermrl's SAC.
3. The memory check counts the critics at --hidden-sizes, not at --crossq.critic-width.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import flax.linen as nn
import flax.struct
import jax
import jax.numpy as jnp
import optax

from ermrl.algos import Agent, AlgoSpec, LearnerSettings
from ermrl.algos.common import adam_step, bundle, make_td_loss, td_abs, td_target
from ermrl.algos.networks import GaussianActor
from ermrl.algos.sac import sample_action
from ermrl.core.fields import POSITIVE, checked, within


@dataclass(frozen=True)
class CrossQConfig:
    """CrossQ's own settings (the paper's Table 4)."""

    critic_width: int = checked(2048, POSITIVE)
    """Width of the critics' two hidden layers."""
    bn_momentum: float = checked(0.99, within(0, 1, "()"))
    """Batch norm's running-average momentum."""
    policy_delay: int = checked(3, POSITIVE)
    """The actor and the temperature learn on every this many critic updates."""
    adam_b1: float = checked(0.5, within(0, 1, "[)"))
    """Adam's first-moment decay, for every optimiser."""


class BNCritic(nn.Module):
    """Q(s, a), batch-normalised at the input and after each hidden layer."""

    width: int
    momentum: float
    train: bool

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        norm = {"use_running_average": not self.train, "momentum": self.momentum}
        x = nn.BatchNorm(**norm)(x)
        for _ in range(2):
            x = nn.BatchNorm(**norm)(nn.relu(nn.Dense(self.width)(x)))
        return nn.Dense(1)(x)[..., 0]


class BNCritics(nn.Module):
    """The twins as one vmapped network, each with its own statistics; (2, batch)."""

    width: int
    momentum: float
    train: bool

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        twins = nn.vmap(BNCritic, variable_axes={"params": 0, "batch_stats": 0},
                        split_rngs={"params": True}, in_axes=None, out_axes=0, axis_size=2)
        return twins(self.width, self.momentum, self.train, name="q")(
            jnp.concatenate([obs, action], -1))


class CrossQState(flax.struct.PyTreeNode):
    actor: Any
    critic: Any
    stats: Any  # the critics' batch statistics: state that is neither parameters nor optimiser
    log_alpha: jax.Array
    actor_opt: Any
    critic_opt: Any
    alpha_opt: Any
    key: jax.Array
    updates: jax.Array


def make(s: LearnerSettings, obs_dim: int, act_dim: int) -> Agent:
    c: CrossQConfig = s.groups["crossq"]
    actor = GaussianActor(s.hidden_sizes, act_dim)  # SAC's clamps of the log std
    critic = BNCritics(c.critic_width, c.bn_momentum, train=True)
    critic_eval = BNCritics(c.critic_width, c.bn_momentum, train=False)
    opt = optax.adam(s.lr, b1=c.adam_b1)
    loss = make_td_loss(s)
    target_entropy = -float(act_dim)  # SAC's default; the initial temperature is 1

    def init(key: jax.Array) -> CrossQState:
        k_actor, k_critic, key = jax.random.split(key, 3)
        obs, act = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
        pa, v = actor.init(k_actor, obs), critic_eval.init(k_critic, obs, act)
        log_alpha = jnp.zeros((), jnp.float32)
        return CrossQState(pa, v["params"], v["batch_stats"], log_alpha, opt.init(pa),
                           opt.init(v["params"]), opt.init(log_alpha), key,
                           jnp.zeros((), jnp.int32))

    def update(st: CrossQState, b: Any) -> tuple[CrossQState, dict, jax.Array]:
        key, k_next, k_pi = jax.random.split(st.key, 3)
        alpha = jnp.exp(st.log_alpha)
        a_next, logp_next = sample_action(*actor.apply(st.actor, b.next_obs), k_next)
        n = b.obs.shape[0]

        def critic_loss(p: Any) -> tuple[jax.Array, tuple[jax.Array, jax.Array, Any]]:
            # One forward pass over (s, a) and (s', a'): the batch statistics are the joint ones.
            both, new = critic.apply({"params": p, "batch_stats": st.stats},
                                     jnp.concatenate([b.obs, b.next_obs]),
                                     jnp.concatenate([b.action, a_next]), mutable=["batch_stats"])
            q, q_next = both[:, :n], both[:, n:]
            y = td_target(b.reward, b.terminated, q_next.min(axis=0) - alpha * logp_next,
                          s.gamma, b.discount)
            return loss(q, y, b.weight), (q, y, new["batch_stats"])

        (lc, (q, y, stats)), g = jax.value_and_grad(critic_loss, has_aux=True)(st.critic)
        pc, critic_opt = adam_step(opt, g, st.critic_opt, st.critic)
        updates = st.updates + 1

        def actor_step(_: None) -> tuple[Any, Any, jax.Array, Any, jax.Array, jax.Array]:
            def actor_loss(p: Any) -> tuple[jax.Array, jax.Array]:
                a, logp = sample_action(*actor.apply(p, b.obs), k_pi)
                qa = critic_eval.apply({"params": pc, "batch_stats": stats}, b.obs, a)
                return jnp.mean(alpha * logp - qa.min(axis=0)), logp

            (la, logp), ga = jax.value_and_grad(actor_loss, has_aux=True)(st.actor)
            pa, actor_opt = adam_step(opt, ga, st.actor_opt, st.actor)
            gt = jax.grad(lambda la_: -jnp.mean(la_ * jax.lax.stop_gradient(
                logp + target_entropy)))(st.log_alpha)
            log_alpha, alpha_opt = adam_step(opt, gt, st.alpha_opt, st.log_alpha)
            return pa, actor_opt, log_alpha, alpha_opt, la, -logp.mean()

        def skip(_: None) -> tuple[Any, Any, jax.Array, Any, jax.Array, jax.Array]:
            nan = jnp.float32(jnp.nan)
            return st.actor, st.actor_opt, st.log_alpha, st.alpha_opt, nan, nan

        pa, actor_opt, log_alpha, alpha_opt, la, entropy = jax.lax.cond(
            updates % c.policy_delay == 0, actor_step, skip, None)
        new = CrossQState(pa, pc, stats, log_alpha, actor_opt, critic_opt, alpha_opt, key,
                          updates)
        metrics = {"critic_loss": lc, "actor_loss": la, "q_mean": q.mean(), "alpha": alpha,
                   "entropy": entropy}
        return new, metrics, td_abs(q, y)

    def act(pa: Any, obs: jax.Array) -> jax.Array:
        return jnp.tanh(actor.apply(pa, obs)[0])

    def behaviour(pa: Any, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        mean, log_std = actor.apply(pa, obs)
        return mean, jnp.exp(log_std)

    def q(v: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        return critic_eval.apply(v, obs, action).min(axis=0)

    return bundle("crossq", True, init, update, act, behaviour, q, lambda st: st.actor,
                  lambda st: {"params": st.critic, "batch_stats": st.stats},
                  ("critic_loss", "actor_loss", "q_mean", "alpha", "entropy"),
                  skipped_metrics=("actor_loss", "entropy"))


# Named as --algo names it (crossq:CROSSQ -> 'crossq'); it reads its own group only (SAC's
# temperature and log-std settings are at SAC's defaults here), which is what a resume and a
# sweep's skip then compare.
CROSSQ = AlgoSpec("crossq", make, group="crossq", settings=CrossQConfig, critics=2,
                  actor_outputs=2)
