"""Array-backed sum and min trees over slots (Schaul et al. 2016, proportional variant).

Leaves live at ``tree[size + i]``; node ``k`` combines ``2k`` and ``2k+1``. Updates recompute
each touched parent from its two children (no running deltas, so no drift), a whole batch per
tree level in numpy. The children of node ``k`` are row ``k`` of ``tree.reshape(-1, 2)``, so a
level costs one gather of both children and one combine, with the index arrays updated in
place (a level of a 2^20-leaf tree is a few numpy calls on B values; there are 20 of them).
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Sequence

import numpy as np


class SegmentTree:
    """Complete binary tree combining leaves with ``op`` (``np.add`` or ``np.minimum``).

    :param capacity: number of leaves used.
    :param op: vectorised binary combiner.
    :param scalar_op: the same combiner on two floats.
    :param neutral: value of an empty leaf (0 for sums, +inf for minima).
    """

    def __init__(self, capacity: int, op: np.ufunc, scalar_op: Callable[[float, float], float], neutral: float) -> None:
        self.size = 1 << max(0, (capacity - 1).bit_length())
        self.op = op
        self.scalar_op = scalar_op
        self.neutral = neutral
        self.depth = self.size.bit_length() - 1
        """Levels above the leaves."""
        self.tree = np.full(2 * self.size, neutral, dtype=np.float64)
        self.children = self.tree.reshape(-1, 2)
        """Row k: the two children of node k (a view of :attr:`tree`)."""
        # plain-float access to the same memory, for set_one; numpy's stub declares the buffer protocol
        # for Python >= 3.12 only, so on 3.11 mypy does not accept an ndarray for memoryview()
        self._cells: memoryview[float] = memoryview(self.tree)  # type: ignore[arg-type]

    def set(self, indices: np.ndarray, values: np.ndarray) -> None:
        """Set leaves (duplicates: the last one wins) and refresh their ancestors."""
        set_leaves((self,), indices, (values,))

    def set_one(self, index: int, value: float) -> None:
        """Set one leaf: a plain loop up the tree, ~20x cheaper than the batch path for one item."""
        tree, op = self._cells, self.scalar_op
        node = index + self.size
        tree[node] = value
        node >>= 1
        while node:
            tree[node] = op(tree[2 * node], tree[2 * node + 1])
            node >>= 1

    def get(self, indices: np.ndarray) -> np.ndarray:
        """Leaf values."""
        return self.tree[np.asarray(indices, dtype=np.int64) + self.size]

    @property
    def root(self) -> float:
        """Combination of all leaves (total for a sum tree, minimum for a min tree)."""
        return float(self.tree[1])


class SumTree(SegmentTree):
    """Sum tree with prefix-sum search, for sampling proportional to leaf values."""

    def __init__(self, capacity: int) -> None:
        super().__init__(capacity, np.add, operator.add, 0.0)

    def find(self, values: np.ndarray) -> np.ndarray:
        """Leaf index i with prefix(i) <= value < prefix(i+1), for each value in [0, total)."""
        values = np.array(values, dtype=np.float64)
        nodes = np.ones(len(values), dtype=np.int64)
        left = np.empty(len(values), dtype=np.float64)
        right = np.empty(len(values), dtype=bool)
        tree = self.tree
        for _ in range(self.depth):
            nodes <<= 1  # the left child
            tree.take(nodes, out=left)
            np.greater_equal(values, left, out=right)
            np.subtract(values, left, out=values, where=right)
            nodes += right
        leaves = nodes - self.size
        # Rounding can land a value just past the last positive leaf of a subtree; step left.
        empty = self.tree[nodes] <= 0.0
        while empty.any():
            leaves[empty] -= 1
            empty = self.tree[leaves + self.size] <= 0.0
        return leaves


class MinTree(SegmentTree):
    """Min tree: the smallest stored priority gives the largest IS weight."""

    def __init__(self, capacity: int) -> None:
        super().__init__(capacity, np.minimum, min, np.inf)


def set_leaves(trees: Sequence[SegmentTree], indices: np.ndarray, values: Sequence[np.ndarray]) -> None:
    """Set the same leaves of trees of one size (``values[t]`` in ``trees[t]``; duplicates: the last
    one wins) and refresh their ancestors, walking the levels once for all trees."""
    nodes = np.asarray(indices, dtype=np.int64) + trees[0].size
    if len(nodes) == 0:
        return
    for tree, value in zip(trees, values, strict=True):
        tree.tree[nodes] = value
    for _ in range(trees[0].depth):
        nodes >>= 1
        for tree in trees:
            pairs = tree.children.take(nodes, axis=0)  # take: half the time of children[nodes]
            tree.tree[nodes] = tree.op(pairs[:, 0], pairs[:, 1])
