"""RPER: scores, ranks vs a brute-force sort, heap invariants, rank sampling and the printed reading."""

import numpy as np
import pytest

from pomsrl.agents.errors import ReplayError
from pomsrl.agents.replay import InverseScoreReplay, RankPrioritizedReplay, TransitionStorage
from pomsrl.agents.replay.rank_order import RankOrder
from pomsrl.agents.replay.robustness_score import RobustnessScore


def _fill(buffer, n, rng):
    rewards, rhos = rng.standard_normal(n) * 3, rng.standard_normal(n)
    slots = [
        buffer.add(np.array([i], dtype=np.float32), np.zeros(1), rewards[i], np.array([i + 1]), False, False, rhos[i])
        for i in range(n)
    ]
    return np.array(slots), rewards.astype(np.float32), rhos.astype(np.float32)


def _rper(n=200, resort_every=1000, **score):
    storage = TransitionStorage(n + 1, (1,), 1, history=1)
    return RankPrioritizedReplay(
        storage, seed=1, score=RobustnessScore(**score), alpha=0.7, beta0=0.5, beta_steps=100, resort_every=resort_every
    )


def test_normalisation_readings():
    r = np.array([1.0, 2.0, 6.0])
    coherent = RobustnessScore(reward_norm="zscore")
    coherent.refresh(r)
    np.testing.assert_allclose(coherent.normalised_reward(r), (r - r.mean()) / r.std())
    printed = RobustnessScore(reward_norm="printed")
    printed.refresh(r)
    np.testing.assert_allclose(printed.normalised_reward(r), np.sqrt((r - r.mean()) ** 2 / r.std()))
    with pytest.raises(ReplayError, match="valid: zscore, printed"):
        RobustnessScore(reward_norm="minmax")


def test_ranks_after_a_resort_equal_a_brute_force_sort():
    rng = np.random.default_rng(0)
    buffer = _rper(k1=1.0, k2=0.5, k3=2.0)
    slots, rewards, rhos = _fill(buffer, 200, rng)
    td = rng.standard_normal(200)
    buffer.update_priorities(slots, td)
    buffer.resort()
    z = (rewards - rewards.astype(np.float64).mean()) / rewards.astype(np.float64).std()
    score = 1.0 * np.abs(td) + 0.5 * z + 2.0 * rhos
    brute_rank = np.empty(200, dtype=int)
    brute_rank[np.argsort(-score, kind="stable")] = np.arange(1, 201)
    np.testing.assert_array_equal(buffer.order.positions(slots) + 1, brute_rank)


def test_heap_stays_a_heap_and_its_top_is_the_exact_maximum():
    rng = np.random.default_rng(1)
    order = RankOrder(300)
    keys = {}
    for step in range(3000):
        slot = int(rng.integers(0, 300))
        if slot in order and rng.random() < 0.2:
            order.remove(slot)
            del keys[slot]
        else:
            keys[slot] = float(rng.standard_normal())
            order.set(slot, keys[slot])
        if step % 100 == 0:
            assert order.is_heap()
            assert order.keys()[0] == max(keys.values())
            assert sorted(order.slots().tolist()) == sorted(keys)


def test_updates_between_resorts_keep_an_approximate_order():
    rng = np.random.default_rng(2)
    buffer = _rper(n=500)
    slots, _, _ = _fill(buffer, 500, rng)
    buffer.update_priorities(slots, rng.standard_normal(500))
    buffer.resort()
    for _ in range(20):
        batch = buffer.sample(32)
        buffer.update_priorities(batch.indices, rng.standard_normal(32) * 2)
    assert buffer.order.is_heap()
    exact = buffer.scored.scores(slots)
    approximate_rank = buffer.order.positions(slots)
    exact_rank = np.argsort(np.argsort(-exact))
    assert np.corrcoef(approximate_rank, exact_rank)[0, 1] > 0.9
    assert buffer.order.keys()[0] == pytest.approx(exact.max())


def test_new_transitions_rank_first():
    rng = np.random.default_rng(3)
    buffer = _rper(n=50)
    slots, _, _ = _fill(buffer, 49, rng)
    buffer.update_priorities(slots, rng.standard_normal(49))
    newest = buffer.add(np.array([99.0]), np.zeros(1), -50.0, np.array([100.0]), False, False, -5.0)
    assert buffer.order.positions(np.array([newest]))[0] == 0


def test_rank_sampling_frequencies_and_weights():
    rng = np.random.default_rng(4)
    n, alpha = 20, 0.7
    buffer = _rper(n=n)
    slots, _, _ = _fill(buffer, n, rng)
    buffer.update_priorities(slots, rng.standard_normal(n))
    buffer.resort()
    p = np.arange(1, n + 1, dtype=float) ** -alpha
    P = p / p.sum()
    counts = np.zeros(n)
    for _ in range(2000):
        batch = buffer.sample(50)
        ranks = buffer.order.positions(batch.indices)
        np.add.at(counts, ranks, 1)
    np.testing.assert_allclose(counts / counts.sum(), P, atol=0.004)
    beta = buffer.beta
    batch = buffer.sample(64)
    ranks = buffer.order.positions(batch.indices)
    expected = (n * P[ranks]) ** -beta / (n * P[-1]) ** -beta
    np.testing.assert_allclose(batch.weights, expected, rtol=1e-5)


def test_printed_reading_gives_inverse_score_priorities():
    rng = np.random.default_rng(5)
    storage = TransitionStorage(40, (1,), 1, history=1)
    buffer = InverseScoreReplay(storage, 0, RobustnessScore(k1=1.0, k2=0.0, k3=1.0), alpha=1.0, score_floor=1e-3)
    slots, _, rhos = _fill(buffer, 30, rng)
    td = rng.random(30) * 3
    buffer.update_priorities(slots, td)
    expected = 1.0 / np.maximum(np.abs(td) + rhos.astype(np.float64), 1e-3)
    np.testing.assert_allclose(buffer.sums.get(slots), expected, rtol=1e-6)


def test_state_dict_round_trip_samples_identically():
    rng = np.random.default_rng(6)
    a = _rper(n=100, resort_every=7)
    slots, _, _ = _fill(a, 100, rng)
    for _ in range(10):
        batch = a.sample(16)
        a.update_priorities(batch.indices, rng.standard_normal(16))
    b = _rper(n=100, resort_every=7)
    b.load_state_dict(a.state_dict())
    for _ in range(10):
        batch_a, batch_b = a.sample(16), b.sample(16)
        np.testing.assert_array_equal(batch_a.indices, batch_b.indices)
        np.testing.assert_array_equal(batch_a.weights, batch_b.weights)
        td = rng.standard_normal(16)
        a.update_priorities(batch_a.indices, td)
        b.update_priorities(batch_b.indices, td)
