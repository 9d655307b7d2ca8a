"""PER: IS weights formula, beta annealing, max priority for new samples, eviction."""

import numpy as np
import pytest

from pomsrl.agents.replay import PrioritizedReplay, TransitionStorage
from pomsrl.agents.replay.prioritized import annealed_beta


def _per(capacity: int = 64, **kwargs) -> PrioritizedReplay:
    return PrioritizedReplay(TransitionStorage(capacity, (2,), 1, history=1), seed=0, **kwargs)


def _add(buffer, i, done=False):
    return buffer.add(np.array([i, -i]), np.array([0.1]), float(i), np.array([i + 1, -i - 1]), done, False)


def test_importance_weights_follow_schaul_formula():
    per = _per(alpha=0.7, beta0=0.5, beta_steps=10)
    slots = np.array([_add(per, i) for i in range(10)])
    td = np.linspace(0.1, 3.0, 10)
    per.update_priorities(slots, td)
    beta = per.beta
    batch = per.sample(32)
    p = (np.abs(td) + per.eps) ** 0.7
    probability = dict(zip(slots.tolist(), p / p.sum()))
    n = 10
    raw = np.array([(n * probability[s]) ** -beta for s in batch.indices])
    max_w = (n * (p.min() / p.sum())) ** -beta
    np.testing.assert_allclose(batch.weights, raw / max_w, rtol=1e-5)
    assert batch.weights.max() <= 1.0 + 1e-6


def test_beta_anneals_linearly_to_one():
    assert annealed_beta(0.4, 0, 100) == pytest.approx(0.4)
    assert annealed_beta(0.4, 50, 100) == pytest.approx(0.7)
    assert annealed_beta(0.4, 100, 100) == 1.0
    assert annealed_beta(0.4, 1000, 100) == 1.0
    per = _per(beta0=0.4, beta_steps=4)
    _add(per, 0)
    seen = []
    for _ in range(6):
        seen.append(per.beta)
        per.sample(4)
    np.testing.assert_allclose(seen, [0.4, 0.55, 0.7, 0.85, 1.0, 1.0])


def test_new_transitions_enter_at_the_max_priority_seen():
    per = _per(alpha=1.0)
    a, b = _add(per, 0), _add(per, 1)
    per.update_priorities(np.array([a, b]), np.array([5.0, 0.5]))
    c = _add(per, 2)
    assert per.sums.get(np.array([c]))[0] == pytest.approx(5.0 + per.eps)


def test_evicted_transitions_are_never_sampled():
    per = _per(capacity=8)
    for i in range(30):
        _add(per, i, done=(i % 4 == 3))
    valid = set(per.storage.valid_slots().tolist())
    drawn = set(per.sample(500).indices.tolist())
    assert drawn <= valid
    assert per.sums.root == pytest.approx(per.sums.get(np.array(sorted(valid))).sum())


def test_state_dict_round_trip_samples_identically():
    rng = np.random.default_rng(7)
    a = _per(capacity=40, alpha=0.6, beta0=0.4, beta_steps=50)
    for i in range(60):  # wraps the ring: some slots evicted
        _add(a, i, done=(i % 9 == 8))
    for _ in range(5):
        batch = a.sample(8)
        a.update_priorities(batch.indices, rng.standard_normal(8))
    b = _per(capacity=40, alpha=0.6, beta0=0.4, beta_steps=50)
    b.load_state_dict(a.state_dict())
    assert b.mins.root == a.mins.root and b.max_priority == a.max_priority
    for _ in range(5):
        batch_a, batch_b = a.sample(8), b.sample(8)
        np.testing.assert_array_equal(batch_a.indices, batch_b.indices)
        np.testing.assert_array_equal(batch_a.weights, batch_b.weights)
        np.testing.assert_array_equal(batch_a.observations, batch_b.observations)
        td = rng.standard_normal(8)
        a.update_priorities(batch_a.indices, td)
        b.update_priorities(batch_b.indices, td)
