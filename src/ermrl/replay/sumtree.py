"""Segment trees for proportional prioritization (docs/method.md §8), vectorised over the batch.

The usual tree is binary; this one has 32 children per node, so that 1M leaves need 4 levels
instead of 20. Every operation walks the levels once with numpy over the whole batch (no Python
loop per sample), and a numpy call costs about a microsecond whatever its size, so the number of
levels is the cost: 5x fewer calls than a binary tree for the same sums (docs/replay.md).
`levels[0]` holds the leaves (capacity padded to a power of 32), `levels[l + 1][j]` reduces
`levels[l][32j : 32j + 32]`, and the last level is the root. Parents are recomputed from their
children rather than adjusted by differences, so the root carries no drift however many updates
it has seen.
"""

from __future__ import annotations

import numpy as np

from ermrl.core.errors import NonFiniteError

ARITY = 32


def level_sizes(capacity: int) -> list[int]:
    """The length of each level, leaves first: capacity padded to a power of 32 (at least 32),
    then each parent level, down to the root's 1."""
    depth = 1
    while ARITY**depth < capacity:
        depth += 1
    return [ARITY ** (depth - k) for k in range(depth + 1)]


class SegmentTree:
    """Leaves and their reduction by `op` (np.add: sum tree; np.minimum: min tree)."""

    def __init__(self, capacity: int, op: np.ufunc, fill: float) -> None:
        sizes = level_sizes(capacity)
        self.size = sizes[0]
        self.op, self.fill = op, fill
        self.levels = [np.full(n, fill, np.float64) for n in sizes]

    @property
    def root(self) -> float:
        return float(self.levels[-1][0])

    def leaves(self, idx: np.ndarray) -> np.ndarray:
        return self.levels[0][idx]

    def set(self, idx: np.ndarray, values: np.ndarray) -> None:
        """Write leaves, then every ancestor level by level. A leaf named twice takes its
        largest value (spec: duplicates in one update are applied once)."""
        idx, values = np.asarray(idx, np.int64), np.asarray(values, np.float64)
        if idx.size == 1:  # every env step adds one: plain slices beat fancy indexing
            i = int(idx[0])
            self.levels[0][i] = values[0]
            for below, above in zip(self.levels, self.levels[1:]):
                i //= ARITY
                above[i] = self.op.reduce(below[i * ARITY:(i + 1) * ARITY])
            return
        if idx.size > 1:
            order = np.lexsort((values, idx))  # by index, then value: a group's last is its max
            idx, values = idx[order], values[order]
            last = np.append(idx[1:] != idx[:-1], True)
            idx, values = idx[last], values[last]
        self.levels[0][idx] = values
        node = idx
        for below, above in zip(self.levels, self.levels[1:]):
            node = node // ARITY  # repeated parents are written twice with the same value
            above[node] = self.op.reduce(below.reshape(-1, ARITY)[node], axis=1)


class SumTree(SegmentTree):
    def __init__(self, capacity: int) -> None:
        super().__init__(capacity, np.add, 0.0)

    def find(self, u: np.ndarray) -> np.ndarray:
        """The leaf i with cum_{i-1} <= u < cum_i for each prefix mass u in [0, total)."""
        u = np.array(u, np.float64)
        node = np.zeros(u.shape, np.int64)
        rows = np.arange(u.size)
        for level in reversed(self.levels[:-1]):
            children = level.reshape(-1, ARITY)[node]  # (batch, ARITY)
            cum = np.cumsum(children, axis=1)
            j = np.minimum((cum <= u[:, None]).sum(axis=1), ARITY - 1)  # first cum_j > u
            u = u - (cum[rows, j] - children[rows, j])
            node = node * ARITY + j
        return node

    def sample(self, n: int, filled: int, rng: np.random.Generator) -> np.ndarray:
        """Stratified: one draw in each of n equal slices of [0, total). A draw that float
        round-off sends to an empty or unfilled leaf is redrawn uniformly."""
        total = self.root
        if not 0.0 < total < np.inf:  # the redraws below would never end
            raise NonFiniteError(f"the replay's priorities sum to {total}: every one is 0, or one "
                                 f"is infinite or NaN (a diverging TD error)")
        u = (np.arange(n) + rng.random(n)) * (total / n)
        idx = self.find(np.minimum(u, np.nextafter(total, 0.0)))
        bad = (idx >= filled) | (self.leaves(idx) <= 0.0)
        while bad.any():
            idx[bad] = self.find(rng.random(int(bad.sum())) * total)
            bad = (idx >= filled) | (self.leaves(idx) <= 0.0)
        return idx


class MinTree(SegmentTree):
    def __init__(self, capacity: int) -> None:
        super().__init__(capacity, np.minimum, np.inf)
