"""Segment trees for proportional prioritisation (spec 10.2), vectorised over the batch.

A complete binary tree in one float64 array: node 1 is the root, node i has children 2i and 2i+1,
the leaves are nodes size..2*size-1 with size the capacity padded to a power of two. Every
operation walks the ~log2(C) levels once with numpy over the whole batch: no Python loop per
sample. Parents are recomputed from their children rather than adjusted by differences, so the
root carries no drift however many updates it has seen.
"""

from __future__ import annotations

import numpy as np


class SegmentTree:
    """Leaves and their reduction by `op` (np.add: sum tree; np.minimum: min tree)."""

    def __init__(self, capacity: int, op: np.ufunc, fill: float) -> None:
        self.size = 1 << max(capacity - 1, 0).bit_length()
        self.op, self.fill = op, fill
        self.tree = np.full(2 * self.size, fill, np.float64)

    @property
    def root(self) -> float:
        return float(self.tree[1])

    def leaves(self, idx: np.ndarray) -> np.ndarray:
        return self.tree[np.asarray(idx) + self.size]

    def set(self, idx: np.ndarray, values: np.ndarray) -> None:
        """Write leaves, then every ancestor level by level. A leaf named twice takes its
        largest value (spec: duplicates in one update are applied once)."""
        idx, values = np.asarray(idx, np.int64), np.asarray(values, np.float64)
        if idx.size > 1:
            order = np.lexsort((values, idx))  # by index, then value: a group's last is its max
            idx, values = idx[order], values[order]
            last = np.append(idx[1:] != idx[:-1], True)
            idx, values = idx[last], values[last]
        node = idx + self.size
        self.tree[node] = values
        while node[0] > 1:  # all leaves share a depth, so each level is one step for all
            node = node >> 1
            self.tree[node] = self.op(self.tree[2 * node], self.tree[2 * node + 1])


class SumTree(SegmentTree):
    def __init__(self, capacity: int) -> None:
        super().__init__(capacity, np.add, 0.0)

    def find(self, u: np.ndarray) -> np.ndarray:
        """The leaf i with cum_{i-1} <= u < cum_i for each prefix mass u in [0, total)."""
        u = np.array(u, np.float64)
        node = np.ones(u.shape, np.int64)
        while node.size and node[0] < self.size:
            left = 2 * node
            mass = self.tree[left]
            right = u >= mass
            u = np.where(right, u - mass, u)
            node = left + right
        return node - self.size

    def sample(self, n: int, filled: int, rng: np.random.Generator) -> np.ndarray:
        """Stratified: one draw in each of n equal slices of [0, total). A draw that float
        round-off sends to an empty or unfilled leaf is redrawn uniformly."""
        total = self.root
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
