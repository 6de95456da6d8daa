"""The step engine's guards: a non-finite action, loss or parameter stops the run in one line
naming the quantity, its value and the step, with what the user does next (exit code 3; the
last good checkpoint is kept, since one is written only after these checks pass)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ermrl.core.errors import NonFiniteError
from ermrl.training.logwindow import LogWindow


class Guards:
    """`hint` says what the user does after a failure (the session knows whether a checkpoint
    exists); `agent.skipped_metrics` are NaN by design on the updates that skip them."""

    def __init__(self, agent: Any, hint: Callable[[], str]) -> None:
        self.skipped, self.hint = frozenset(agent.skipped_metrics), hint

    def fail(self, what: str) -> None:
        raise NonFiniteError(f"{what}; {self.hint()}")

    def check(self, window: LogWindow, state: Any, t: int) -> dict[str, np.ndarray]:
        """Losses of the window (naming the first bad step) and every parameter; returns the
        window's losses stacked, for the train.csv row."""
        stacked = window.stacked()
        for k, v in stacked.items():
            bad = np.flatnonzero(np.isinf(v) if k in self.skipped else ~np.isfinite(v))
            if bad.size:
                self.fail(f"non-finite {k} ({v[bad[0]]}) at step {window.update_steps[bad[0]]}")
        if (name := nonfinite_leaf(state)) is not None:
            self.fail(f"non-finite parameter {name} at step {t}")
        return stacked


def nonfinite_leaf(tree: Any) -> str | None:
    """The path of the first floating leaf holding a NaN or inf, or None (one jitted check on
    the device; the host copy only when something is wrong)."""
    if bool(_all_finite(tree)):
        return None
    leaves = jax.tree_util.tree_flatten_with_path(jax.device_get(tree))[0]
    return next(jax.tree_util.keystr(p) for p, x in leaves
                if np.issubdtype(x.dtype, np.floating) and not np.isfinite(x).all())


@jax.jit
def _all_finite(tree: Any) -> jax.Array:
    leaves = [x for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.floating)]
    return jnp.all(jnp.stack([jnp.isfinite(x).all() for x in leaves]))
