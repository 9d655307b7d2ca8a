"""Sum/min trees against brute force, and PER sampling frequencies against priorities."""

import numpy as np
import pytest

from pomsrl.agents.replay import PrioritizedReplay, TransitionStorage
from pomsrl.agents.replay.segment_tree import MinTree, SumTree


def test_sum_and_min_tree_match_brute_force_after_random_updates():
    rng = np.random.default_rng(0)
    capacity = 37  # not a power of two
    sums, mins = SumTree(capacity), MinTree(capacity)
    leaves = np.zeros(capacity)
    for _ in range(200):
        idx = rng.integers(0, capacity, size=rng.integers(1, 9))
        values = rng.random(len(idx)) * 10
        sums.set(idx, values)
        mins.set(idx, values)
        leaves[idx] = values  # numpy: the last duplicate wins, as in the tree
        # Invariant: every inner node is the sum (min) of its children.
        inner = np.arange(1, sums.size)
        np.testing.assert_allclose(sums.tree[inner], sums.tree[2 * inner] + sums.tree[2 * inner + 1])
        np.testing.assert_array_equal(mins.tree[inner], np.minimum(mins.tree[2 * inner], mins.tree[2 * inner + 1]))
    assert sums.root == pytest.approx(leaves.sum())
    written = leaves[leaves > 0]
    assert mins.root == written.min()


def test_find_is_the_prefix_sum_inverse():
    rng = np.random.default_rng(1)
    capacity = 50
    tree = SumTree(capacity)
    values = rng.random(capacity)
    values[[3, 17, 49]] = 0.0  # empty leaves must never be found
    tree.set(np.arange(capacity), values)
    queries = rng.random(5000) * values.sum()
    expected = np.searchsorted(np.cumsum(values), queries, side="right")
    np.testing.assert_array_equal(tree.find(queries), expected)
    edge = tree.find(np.array([np.nextafter(values.sum(), 0.0)]))
    assert values[edge[0]] > 0


def _filled_per(priorities: np.ndarray, alpha: float) -> PrioritizedReplay:
    storage = TransitionStorage(len(priorities) + 1, (1,), 1, history=1)
    per = PrioritizedReplay(storage, seed=3, alpha=alpha, beta0=0.4, beta_steps=1000)
    slots = [per.add(np.array([i]), np.zeros(1), 0.0, np.array([i + 1]), False, False) for i in range(len(priorities))]
    per.update_priorities(np.array(slots), priorities - per.eps)
    return per


def test_per_sampling_frequencies_follow_priorities():
    """Chi-square goodness of fit of 200k draws to P(i) = p_i^alpha / sum p^alpha (fixed seed)."""
    priorities = np.array([0.1, 0.5, 1.0, 2.0, 4.0, 0.25, 3.0, 1.5])
    alpha = 0.6
    per = _filled_per(priorities, alpha)
    counts = np.zeros(len(priorities))
    for _ in range(2000):
        np.add.at(counts, per.sample(100).indices, 1)
    expected_p = priorities**alpha / (priorities**alpha).sum()
    expected = expected_p * counts.sum()
    chi2 = ((counts - expected) ** 2 / expected).sum()
    # 7 degrees of freedom: the 99.9% quantile is 24.3. Stratified sampling only lowers chi2.
    assert chi2 < 24.3
    np.testing.assert_allclose(counts / counts.sum(), expected_p, atol=0.005)
