"""Small shared math and the `Agent` bundle of pure, jitted functions."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

Params = Any
Metrics = dict[str, jax.Array]


class Agent(NamedTuple):
    """An algorithm as pure functions over an explicit state pytree (networks, optimisers, key).

    - init(key) -> state
    - act(state, obs) -> deterministic action in [-1, 1] (evaluation; SAC: tanh of the mean)
    - behaviour(state, obs) -> (loc, scale): DDPG/TD3 (mu(s), 0); SAC the pre-tanh mean and std.
      Exploration (explore.py) turns these into the executed action.
    - update(state, batch) -> (state, metrics)
    - q(state, obs, action) -> min over the critics of Q(s, a)
    - actor_params(state) -> the actor's parameters, for export
    """

    name: str
    stochastic: bool
    init: Callable[[jax.Array], Any]
    act: Callable[[Any, jax.Array], jax.Array]
    behaviour: Callable[[Any, jax.Array], tuple[jax.Array, jax.Array]]
    update: Callable[[Any, Any], tuple[Any, Metrics]]
    q: Callable[[Any, jax.Array, jax.Array], jax.Array]
    actor_params: Callable[[Any], Params]
    metric_names: tuple[str, ...]


def soft_update(target: Params, online: Params, tau: float) -> Params:
    """theta' <- tau * theta + (1 - tau) * theta'."""
    return jax.tree.map(lambda t, o: tau * o + (1.0 - tau) * t, target, online)


def td_target(reward: jax.Array, terminated: jax.Array, next_value: jax.Array,
              gamma: float) -> jax.Array:
    """y = r + gamma * (1 - terminated) * V(s'); truncated steps have terminated = 0."""
    return jax.lax.stop_gradient(reward + gamma * (1.0 - terminated) * next_value)


def adam_step(opt: optax.GradientTransformation, grads: Params, opt_state: Any,
              params: Params) -> tuple[Params, Any]:
    updates, opt_state = opt.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state


def mse(pred: jax.Array, target: jax.Array) -> jax.Array:
    """Mean over the batch (last axis), summed over critics (leading axis)."""
    return jnp.sum(jnp.mean((pred - target) ** 2, axis=-1))
