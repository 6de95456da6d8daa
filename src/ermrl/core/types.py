"""Plain data types shared by replay, algorithms and the training loop, and the protocols through
which the loop talks to replays and explorers (numpy only)."""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np


class Transition(NamedTuple):
    """One environment step, as the loop hands it to a replay."""

    obs: np.ndarray
    action: np.ndarray
    reward: float
    next_obs: np.ndarray
    """The real next observation, also when the episode was truncated there."""
    terminated: bool
    """True only for a true terminal: a time-limit truncation stores False, so it bootstraps."""
    key: bool = False
    """AN2N flagged the step key: ERM stores it in its key buffer; the other replays ignore it."""
    truncated: bool = False
    """The episode ended here without a terminal (a time limit): an n-step sum stops here too."""
    discount: float | None = None
    """gamma^n' of an n-step transition (replay/nstep.py); None: one step, the learner's gamma."""


class Batch(NamedTuple):
    """A minibatch of transitions, float32, leading axis = batch.

    `terminated` is 1.0 only for true terminals; a time-limit truncation stores 0.0 and the real
    final observation as `next_obs`, so the target bootstraps through it.
    """

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    weight: np.ndarray | None = None
    """Importance-sampling weights (PER); None means every row counts the same."""
    discount: np.ndarray | None = None
    """Each row's bootstrap discount gamma^n' (n-step returns); None: the learner's gamma, so
    one-step batches reach the jitted update exactly as they always have."""

    @classmethod
    def concat(cls, parts: list[Batch]) -> Batch:
        """The rows of `parts` in order; an optional column stays None only where every part
        lacks it."""
        return cls(*(None if cols[0] is None else np.concatenate(cols)  # type: ignore[arg-type]
                     for cols in zip(*parts)))  # (the optional columns are None or arrays)


class Sample(NamedTuple):
    """What a replay's `sample` returns."""

    batch: Batch
    slots: np.ndarray
    """Ring slot of each row, to hand back to `update_priorities`."""
    from_key: np.ndarray
    """True where the row came from ERM's key buffer (diagnostics)."""


class Replay(Protocol):
    """What the training loop needs of a replay (replay/): the loop never asks which one it is."""

    prioritized: bool
    train_columns: tuple[str, ...]

    def __len__(self) -> int: ...
    def add(self, tr: Transition) -> None: ...
    def sample(self, n: int, rng: np.random.Generator, progress: float) -> Sample: ...
    def update_priorities(self, index: np.ndarray, td_abs: np.ndarray) -> None: ...
    def due(self, owed: int, episode_end: bool) -> int:
        """How many updates to run now, of the `owed` this step earned (`episode_end`: the
        episode, or the run, ends with this step). Most replays run them at once; ERE's
        episodic mode keeps them for the episode's end, then begins their phase."""
        ...
    def train_row(self) -> dict:
        """Its train.csv values since the last row (its `train_columns`); starts a new window."""
        ...
    def state(self) -> dict: ...
    def restore(self, s: dict) -> None: ...


class Explorer(Protocol):
    """What the training loop needs of an exploration rule (explore.py)."""

    train_columns: tuple[str, ...]

    def __call__(self, obs: np.ndarray, loc: np.ndarray, scale: np.ndarray,
                 rng: np.random.Generator, progress: float) -> tuple[np.ndarray, bool]: ...
    def observe_evaluation(self, episodes: Any, value: Any, q: Any = None) -> None: ...
    def train_row(self, steps: int) -> dict:
        """Its train.csv values over the last `steps` env steps; starts a new window."""
        ...
    def state(self) -> dict: ...
    def restore(self, s: dict) -> None: ...
