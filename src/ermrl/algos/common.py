"""Small shared math and the `Agent` bundle of pure, jitted functions."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from jax.typing import ArrayLike

from ermrl.core.config import RunConfig, plugin_groups
from ermrl.core.settings import LAPConfig, SACConfig, TD3Config

Params = Any
Metrics = dict[str, jax.Array]


class Agent(NamedTuple):
    """An algorithm as pure functions over an explicit state pytree (networks, optimisers, key).

    - init(key) -> state
    - act(state, obs) -> deterministic action in [-1, 1] (evaluation; SAC: tanh of the mean)
    - behaviour(state, obs) -> (loc, scale): DDPG/TD3 (mu(s), 0); SAC the pre-tanh mean and std.
      Exploration (explore.py) turns these into the executed action.
    - update(state, batch) -> (state, metrics, td_abs): the pure update, jitted and not
      donating (the exact-math tests step it from one state twice); td_abs is the per-row
      |TD error| that a prioritized replay gets back, never a train.csv column
    - train_step(state, batch, obs) -> (state, metrics, td_abs, behaviour(new state, obs)): the training
      loop's one call per update. It consumes `state` (its buffers are donated and reused for the
      new state, so the old one must not be used again) and returns the behaviour for the next
      observation under the new parameters, which saves the loop a second call per env step.
    - q(state, obs, action) -> min over the critics of Q(s, a)
    - actor_params(state) -> the actor's parameters, for export
    - skipped_metrics: metrics that are NaN on the updates that skip them (TD3's actor_loss on
      its critic-only updates); the loop's finite check lets NaN pass for these, never inf
    """

    name: str
    stochastic: bool
    init: Callable[[jax.Array], Any]
    act: Callable[[Any, ArrayLike], jax.Array]
    behaviour: Callable[[Any, ArrayLike], tuple[jax.Array, jax.Array]]
    update: Callable[[Any, Any], tuple[Any, Metrics, jax.Array]]
    train_step: Callable[[Any, Any, Any], tuple[Any, Metrics, jax.Array, tuple[jax.Array, jax.Array]]]
    q: Callable[[Any, ArrayLike, ArrayLike], jax.Array]
    actor_params: Callable[[Any], Params]
    metric_names: tuple[str, ...]
    skipped_metrics: tuple[str, ...] = ()


def bundle(name: str, stochastic: bool, init: Callable[[jax.Array], Any],
           update: Callable[[Any, Any], tuple[Any, Metrics, jax.Array]],
           act: Callable[[Params, jax.Array], jax.Array],
           behaviour: Callable[[Params, jax.Array], tuple[jax.Array, jax.Array]],
           q: Callable[[Params, jax.Array, jax.Array], jax.Array],
           actor_of: Callable[[Any], Params], critic_of: Callable[[Any], Params],
           metric_names: tuple[str, ...], skipped_metrics: tuple[str, ...] = ()) -> Agent:
    """Jit an algorithm's pure functions into an `Agent`.

    `act`, `behaviour` and `q` take the parameters they need, not the state: dispatching a jitted
    call costs time per leaf of its arguments, and the full state has ~10x more leaves."""
    act_j, behaviour_j, q_j = jax.jit(act), jax.jit(behaviour), jax.jit(q)

    def train_step(s: Any, b: Any, obs: jax.Array) -> tuple[Any, Metrics, jax.Array, Any]:
        s, metrics, td = update(s, b)
        return s, metrics, td, behaviour(actor_of(s), obs)

    return Agent(name, stochastic, init, lambda s, o: act_j(actor_of(s), o),
                 lambda s, o: behaviour_j(actor_of(s), o), jax.jit(update),
                 jax.jit(train_step, donate_argnums=0),
                 lambda s, o, a: q_j(critic_of(s), o, a), actor_of, metric_names,
                 skipped_metrics)


def copy_tree(tree: Params) -> Params:
    """Fresh buffers for a target network: a donated state must not hold one buffer twice."""
    return jax.tree.map(jnp.copy, tree)


def soft_update(target: Params, online: Params, tau: float) -> Params:
    """theta' <- tau * theta + (1 - tau) * theta'."""
    return jax.tree.map(lambda t, o: tau * o + (1.0 - tau) * t, target, online)


def td_target(reward: jax.Array, terminated: jax.Array, next_value: jax.Array,
              gamma: float, discount: jax.Array | None = None) -> jax.Array:
    """y = r + gamma * (1 - terminated) * V(s'); truncated steps have terminated = 0. An n-step
    batch's per-row `discount` (gamma^n') stands in for gamma; without one the expression is
    the one-step one, unchanged, so a one-step run compiles to the same computation."""
    if discount is None:
        return jax.lax.stop_gradient(reward + gamma * (1.0 - terminated) * next_value)
    return jax.lax.stop_gradient(reward + discount * (1.0 - terminated) * next_value)


def adam_step(opt: optax.GradientTransformation, grads: Params, opt_state: Any,
              params: Params) -> tuple[Params, Any]:
    updates, opt_state = opt.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state


def mse(pred: jax.Array, target: jax.Array) -> jax.Array:
    """Mean over the batch (last axis), summed over critics (leading axis)."""
    return jnp.sum(jnp.mean((pred - target) ** 2, axis=-1))


def huber(delta: jax.Array, kappa: float = 1.0) -> jax.Array:
    """0.5 d^2 for |d| <= kappa, kappa (|d| - kappa / 2) beyond: gradient d, then kappa sign(d)."""
    a = jnp.abs(delta)
    return jnp.where(a <= kappa, 0.5 * delta**2, kappa * (a - 0.5 * kappa))


def pal(delta: jax.Array, alpha: float, kappa: float = 1.0) -> jax.Array:
    """PAL's per-sample loss (Fujimoto et al. 2020, eq. 12 with their code's kappa): its
    gradient is LAP's Huber gradient times LAP's priority max(|d|, kappa)^alpha."""
    a = jnp.abs(delta)
    return jnp.where(a < kappa, kappa**alpha * 0.5 * delta**2,
                     kappa * a ** (1.0 + alpha) / (1.0 + alpha))


CriticLoss = Callable[[jax.Array, jax.Array, Any], jax.Array]


def td_loss(kind: str, alpha: float = 0.4, kappa: float = 1.0) -> CriticLoss:
    """loss(q, y, weight) for q of shape (critics, batch): the batch mean per critic, summed.

    mse: squared TD error, times the importance weights when the replay gives them (PER);
    huber: LAP's; pal: PAL's, over the detached batch mean of max(max_j |d_j|, kappa)^alpha."""

    def loss(q: jax.Array, y: jax.Array, weight: Any) -> jax.Array:
        if kind == "huber":
            return jnp.sum(jnp.mean(huber(q - y, kappa), axis=-1))
        if kind == "pal":
            d = q - y
            lam = jnp.mean(jnp.maximum(jnp.abs(d).max(axis=0), kappa) ** alpha)
            return jnp.sum(jnp.mean(pal(d, alpha, kappa), axis=-1)) / jax.lax.stop_gradient(lam)
        if weight is None:
            return mse(q, y)
        return jnp.sum(jnp.mean(weight * (q - y) ** 2, axis=-1))

    return loss


class LearnerSettings(NamedTuple):
    """What an algorithm's `make` is built from: a RunConfig's (`of`) learner fields and groups,
    or anyone's own (a test's, a benchmark's)."""

    hidden_sizes: tuple[int, ...] = RunConfig.hidden_sizes
    lr: float = RunConfig.lr
    gamma: float = RunConfig.gamma
    tau: float = RunConfig.tau
    td_loss: str = "mse"
    """'mse' (importance-weighted where the batch has weights), 'huber' (LAP) or 'pal'."""
    lap: LAPConfig = LAPConfig()
    td3: TD3Config = TD3Config()
    sac: SACConfig = SACConfig()
    groups: Mapping[str, Any] = MappingProxyType({})
    """The settings groups of kinds from the user's own package, by name (an algorithm of
    your own reads its `AlgoSpec.settings` here; core.config.with_groups)."""

    @classmethod
    def of(cls, cfg: RunConfig, td_loss: str = "mse") -> LearnerSettings:
        """`td_loss`: the one cfg's replay asks for (training.kinds.td_loss)."""
        return cls(cfg.hidden_sizes, cfg.lr, cfg.gamma, cfg.tau, td_loss, cfg.lap, cfg.td3,
                   cfg.sac, MappingProxyType(plugin_groups(cfg)))


def make_td_loss(s: LearnerSettings) -> CriticLoss:
    return td_loss(s.td_loss, s.lap.alpha, s.lap.min_priority)


def td_abs(q: jax.Array, y: jax.Array) -> jax.Array:
    """Per-sample |TD error|, the larger over twin critics (PER-TD3's convention): what a
    prioritized replay gets back through `update_priorities`."""
    return jax.lax.stop_gradient(jnp.abs(q - y).max(axis=0))
