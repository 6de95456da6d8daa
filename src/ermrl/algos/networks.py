"""Actors and critics (flax.linen). Actions live in [-1, 1]; envs.py rescales to the env's box.

Layers use PyTorch's default initialisation (uniform in +-1/sqrt(fan_in) for weights and biases),
as the reference implementations (TD3.py, SB3, CleanRL) do, so learning curves compare like for like.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp


def _torch_uniform(fan_in: int):
    bound = 1.0 / jnp.sqrt(fan_in)

    def init(key: jax.Array, shape: Sequence[int], dtype=jnp.float32) -> jax.Array:
        return jax.random.uniform(key, shape, dtype, -bound, bound)

    return init


class MLP(nn.Module):
    """ReLU MLP; the layers are named Dense_0..Dense_n so that policy.py can read them back."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for i, width in enumerate([*self.hidden, self.out]):
            init = _torch_uniform(x.shape[-1])
            x = nn.Dense(width, kernel_init=init, bias_init=init, name=f"Dense_{i}")(x)
            if i < len(self.hidden):
                x = nn.relu(x)
        return x


class Actor(nn.Module):
    """Deterministic policy mu(s) = tanh(MLP(s)) (DDPG, TD3)."""

    hidden: Sequence[int]
    act_dim: int

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return jnp.tanh(MLP(self.hidden, self.act_dim, name="net")(obs))


class GaussianActor(nn.Module):
    """SAC policy head: pre-tanh mean and clamped log std; the action is tanh(mean + std * xi)."""

    hidden: Sequence[int]
    act_dim: int
    log_std_min: float = -20.0
    log_std_max: float = 2.0

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        out = MLP(self.hidden, 2 * self.act_dim, name="net")(obs)
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, self.log_std_min, self.log_std_max)


class Critic(nn.Module):
    """Q(s, a) for `n` independent critics at once (vmapped parameters); output shape (n, batch)."""

    hidden: Sequence[int]
    n: int = 1

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        ensemble = nn.vmap(
            MLP, variable_axes={"params": 0}, split_rngs={"params": True},
            in_axes=None, out_axes=0, axis_size=self.n,
        )
        return ensemble(self.hidden, 1, name="q")(jnp.concatenate([obs, action], -1))[..., 0]

    def values(self, params: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        """Q(s, a), shape (n, batch): what `apply` computes, with a lone critic (n = 1) run as a
        plain MLP on its parameters' only slice. Vmapped, XLA forms a lone critic's weight
        gradients as (dy^T x)^T and reads them transposed in each of Adam's loops; plain, it forms
        x^T dy as the actor's layers do (DDPG's update 7% faster, docs/performance.md). The same
        sums in another order: gradients agree to float32 rounding, not bit for bit."""
        if self.n != 1:
            return forward(self, params, obs, action)
        one = jax.tree.map(lambda w: w[0], params["params"]["q"])
        x = jnp.concatenate([obs, action], -1)
        return forward(MLP(self.hidden, 1, parent=None), {"params": one}, x)[None, :, 0]


def forward(module: nn.Module, params: Any, *inputs: jax.Array) -> Any:
    """`module.apply(params, *inputs)`: what a network computes with no mutable collections
    (flax's annotations say the value or a (value, state) pair, and a type checker cannot tell
    which; the trace is apply's own)."""
    return module.apply(params, *inputs)


def squashed_log_prob(u: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """log pi(tanh(u)) for u ~ N(mean, std^2), with the tanh Jacobian correction, summed over dims.

    log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), the stable form (SAC paper, appendix C).
    """
    gauss = -0.5 * (((u - mean) / jnp.exp(log_std)) ** 2 + 2 * log_std + jnp.log(2 * jnp.pi))
    jac = 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))
    return jnp.sum(gauss - jac, axis=-1)
