"""RPER: normalised scores, ranks vs a brute-force sort, the approximate order, rank sampling, printed reading."""

import hashlib

import numpy as np
import pytest

from pomsrl.agents.config import ReplayConfig
from pomsrl.agents.errors import ReplayError
from pomsrl.agents.replay import InverseScoreReplay, RankPrioritizedReplay, TransitionStorage, make_buffer, rank_order
from pomsrl.agents.replay.rank_order import descending_order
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
    td, r, rho = np.array([0.5, 1.0, 4.0]), np.array([1.0, 2.0, 6.0]), np.array([-3.0, 0.0, 30.0])
    coherent = RobustnessScore(k1=1.0, k2=2.0, k3=0.5)
    coherent.refresh(td, r, rho)

    def z(x):
        return (x - x.mean()) / x.std()

    np.testing.assert_allclose(coherent(td, r, rho), z(td) + 2.0 * z(r) + 0.5 * z(rho))
    printed = RobustnessScore(norm="printed")
    printed.refresh(td, r, rho)
    np.testing.assert_allclose(printed.normalised_reward(r), np.sqrt((r - r.mean()) ** 2 / r.std()))
    np.testing.assert_allclose(printed(td, r, rho), td + np.sqrt((r - r.mean()) ** 2 / r.std()) + rho)
    with pytest.raises(ReplayError, match="valid: zscore, printed"):
        RobustnessScore(norm="minmax")


def test_each_term_has_unit_spread_so_the_weights_mean_what_they_say():
    """Raw terms of very different size (TD ~ 1000, rho in metres) weigh as k1:k2:k3 after z-scoring."""
    rng = np.random.default_rng(7)
    td, r, rho = np.abs(rng.standard_normal(5000)) * 1000, rng.standard_normal(5000), rng.standard_normal(5000) * 20
    score = RobustnessScore(k1=1.0, k2=1.0, k3=1.0)
    score.refresh(td, r, rho)
    total = score(td, r, rho)
    for term in (td, r, rho):
        assert np.corrcoef(total, term)[0, 1] == pytest.approx(1 / np.sqrt(3), abs=0.05)


def test_ranks_after_a_resort_equal_a_brute_force_sort():
    rng = np.random.default_rng(0)
    buffer = _rper(k1=1.0, k2=0.5, k3=2.0)
    slots, rewards, rhos = _fill(buffer, 200, rng)
    td = rng.standard_normal(200)
    buffer.update_priorities(slots, td)
    buffer.resort()

    def z(x):
        x = x.astype(np.float64)
        return (x - x.mean()) / x.std()

    score = 1.0 * z(np.abs(td)) + 0.5 * z(rewards) + 2.0 * z(rhos)
    brute_rank = np.empty(200, dtype=int)
    brute_rank[np.argsort(-score, kind="stable")] = np.arange(1, 201)
    np.testing.assert_array_equal(buffer.order.ranks(slots) + 1, brute_rank)


def test_replayed_transitions_wait_at_the_end_until_the_next_resort():
    rng = np.random.default_rng(1)
    buffer = _rper(n=300, resort_every=10)
    slots, _, _ = _fill(buffer, 300, rng)
    buffer.update_priorities(slots, rng.standard_normal(300))  # update 1
    buffer.resort()
    batch = buffer.sample(32)
    buffer.update_priorities(batch.indices, rng.standard_normal(32))  # update 2: not a resort
    replayed = np.unique(batch.indices)
    ranks = buffer.order.ranks(replayed)
    n = len(buffer.order)  # their old entries in the sorted segment went stale
    assert sorted(ranks.tolist()) == list(range(n - len(replayed), n))
    for _ in range(8):  # updates 3 .. 10: the tenth re-sorts
        batch = buffer.sample(32)
        buffer.update_priorities(batch.indices, rng.standard_normal(32))
    exact = buffer.scored.scores(slots)
    np.testing.assert_array_equal(buffer.order.ranks(slots), np.argsort(np.lexsort((slots, -exact))))


def test_evicted_slots_are_never_sampled():
    rng = np.random.default_rng(2)
    storage = TransitionStorage(60, (1,), 1, history=1)
    buffer = RankPrioritizedReplay(storage, seed=1, score=RobustnessScore(), resort_every=1000)
    for i in range(200):  # the ring turns over three times: stale entries pile up between resorts
        ended = i % 25 == 24
        buffer.add(
            np.array([i], dtype=np.float32), np.zeros(1), 0.0, np.array([i + 1], dtype=np.float32), ended, False, 0.0
        )
        if i % 10 == 9:
            batch = buffer.sample(16)
            assert storage.is_transition[batch.indices].all()
            buffer.update_priorities(batch.indices, rng.standard_normal(16))
    assert buffer.order.live() == storage.n_transitions


def test_new_transitions_rank_first():
    rng = np.random.default_rng(3)
    buffer = _rper(n=50)
    slots, _, _ = _fill(buffer, 49, rng)
    buffer.update_priorities(slots, rng.standard_normal(49))
    newest = buffer.add(np.array([99.0]), np.zeros(1), -50.0, np.array([100.0]), False, False, -5.0)
    assert buffer.order.ranks(np.array([newest]))[0] == 0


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
        ranks = buffer.order.ranks(batch.indices)
        np.add.at(counts, ranks, 1)
    np.testing.assert_allclose(counts / counts.sum(), P, atol=0.004)
    beta = buffer.beta
    batch = buffer.sample(64)
    ranks = buffer.order.ranks(batch.indices)
    expected = (n * P[ranks]) ** -beta / (n * P[-1]) ** -beta
    np.testing.assert_allclose(batch.weights, expected, rtol=1e-5)


def test_stale_entries_are_redrawn_so_live_ranks_keep_their_relative_odds():
    """Between re-sorts replayed slots leave stale entries at their old ranks; a sample that hits
    one is redrawn, so live positions are drawn with P(rank) conditioned on being live."""
    rng = np.random.default_rng(5)
    n, alpha = 20, 0.7
    buffer = _rper(n=2 * n, resort_every=10**6)  # room for the stale entries: no compaction
    slots, _, _ = _fill(buffer, n, rng)
    buffer.update_priorities(slots, rng.standard_normal(n))
    buffer.resort()
    top = buffer.order.sorted[:6]  # the six best: most of the mass goes stale
    buffer.update_priorities(top, rng.standard_normal(6))
    positions = buffer.order.ranks(slots)  # of the live entries, in the ranking with stale ones
    p = (positions + 1.0) ** -alpha
    expected = p / p.sum()
    counts = np.zeros(n)
    for _ in range(2000):
        batch = buffer.sample(50)  # not updated: the order (and its stale entries) stays
        np.add.at(counts, np.searchsorted(slots, batch.indices), 1)
    np.testing.assert_allclose(counts / counts.sum(), expected, atol=0.004)


def test_printed_reading_gives_inverse_score_priorities():
    rng = np.random.default_rng(5)
    storage = TransitionStorage(40, (1,), 1, history=1)
    score = RobustnessScore(k1=1.0, k2=0.0, k3=1.0, norm="printed")
    buffer = InverseScoreReplay(storage, 0, score, alpha=1.0, score_floor=1e-3)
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


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_descending_order_is_lexsort_by_key_then_slot(seed):
    """The fast re-sort gives exactly lexsort's order, ties (many +inf, repeated values) by slot."""
    rng = np.random.default_rng(seed)
    slots = rng.permutation(5000)
    keys = np.round(rng.standard_normal(5000), 1)  # about 60 distinct values: long runs of ties
    keys[rng.random(5000) < 0.1] = np.inf
    np.testing.assert_array_equal(descending_order(slots, keys), np.lexsort((slots, -keys)))
    distinct = rng.standard_normal(5000)
    np.testing.assert_array_equal(descending_order(slots, distinct), np.lexsort((slots, -distinct)))


def _pinned_draws(kind, **extra):
    """Every slot drawn in a scripted run: two lanes, h = 2, n_step = 2, a ring that turns over twice."""
    cfg = ReplayConfig(kind=kind, capacity=300, n_step=2, alpha=0.7, beta0=0.5, **extra)
    buffer = make_buffer(cfg, (2,), 1, 2, seed=7, beta_steps=100, lanes=2, gamma=0.9)
    rng = np.random.default_rng(2016)
    drawn = []
    for step in range(700):
        buffer.add(
            rng.standard_normal(2),
            rng.standard_normal(1),
            float(rng.standard_normal()),
            rng.standard_normal(2),
            bool(rng.random() < 0.02),
            bool(step % 97 == 96),
            float(rng.standard_normal()),
            lane=step % 2,
        )
        if step >= 50 and step % 5 == 0:
            batch = buffer.sample(32)
            drawn.append(batch.indices)
            buffer.update_priorities(batch.indices, rng.standard_normal(32))
    drawn = np.concatenate(drawn)
    return hashlib.sha256(drawn.astype("<i8").tobytes()).hexdigest()[:16], drawn[:8].tolist()


@pytest.mark.parametrize("filter_below", [rank_order.FILTER_BELOW, 0])
def test_rper_draws_are_pinned(monkeypatch, filter_below):
    """The exact slots of a seeded run (evictions, stale entries, compactions, re-sorts), as 0.2.0
    drew them: a change of the sampling stream shows here, not only in a training run's numbers.
    Both ways of compacting (a plain filter for small sorted segments, hidden positions above)."""
    monkeypatch.setattr(rank_order, "FILTER_BELOW", filter_below)
    assert _pinned_draws("rper", resort_every=10) == ("c434fbc360b7faeb", [0, 0, 0, 0, 150, 150, 150, 1])


def test_per_draws_are_pinned():
    assert _pinned_draws("per") == ("daeaf0ffc3f1a34e", [0, 3, 4, 5, 6, 9, 9, 12])


def test_compaction_by_hidden_positions_is_the_filtered_ranking():
    """Above FILTER_BELOW a compaction hides the stale entries of the sorted segment instead of
    rewriting it; the ranking read through it is the filter's, entry for entry."""
    rng = np.random.default_rng(8)
    capacity = 3 * rank_order.FILTER_BELOW
    order = rank_order.RankOrder(capacity)
    slots = np.arange(capacity - 100)
    order.resort(slots, rng.standard_normal(len(slots)))
    for round_ in range(6):
        for slot in rng.choice(slots, 50, replace=False):  # evictions (some re-stored at once)
            order.remove(int(slot))
            if rng.random() < 0.5:
                order.admit(int(slot))
        order.replayed(rng.choice(slots, 700))
        codes = {"fresh": rank_order.FRESH, "sorted": rank_order.SORTED, "pending": rank_order.PENDING}
        expected = {name: getattr(order, name) for name in codes}
        expected = {name: entries[order.segment[entries] == codes[name]] for name, entries in expected.items()}
        order.compact()
        for name in codes:
            np.testing.assert_array_equal(getattr(order, name), expected[name], err_msg=f"{name}, round {round_}")
        assert len(order) == order.live()
        ranking = np.concatenate([expected["fresh"], expected["sorted"], expected["pending"]])
        positions = rng.integers(0, len(ranking), 500)
        found, live = order.at(positions)
        np.testing.assert_array_equal(found, ranking[positions])
        assert live.all()


def test_a_ranking_longer_than_the_capacity_extends_the_rank_table():
    """A slot replayed, evicted, stored again and replayed again before a re-sort has two live
    pending entries; with fewer free slots than such duplicates the compacted ranking outgrew the
    capacity and sampling failed (IndexError in 0.2.0). It goes on now, drawing stored transitions."""
    storage = TransitionStorage(8, (1,), 1, history=1)
    buffer = RankPrioritizedReplay(storage, seed=0, score=RobustnessScore(), resort_every=1000)

    def add(i):
        return buffer.add(np.array([i], np.float32), np.zeros(1), 0.0, np.array([i + 1], np.float32), False, False, 0.0)

    slots = [add(i) for i in range(7)]
    buffer.update_priorities(np.array(slots), np.ones(7))  # all pending
    for i in range(7, 10):  # each evicts the oldest (pending) slot; the new transition is replayed at once
        buffer.update_priorities(np.array([add(i)]), np.ones(1))
    table = buffer.rank_cdf.copy()
    assert len(buffer.order) == 10 > storage.capacity
    for _ in range(20):
        assert storage.is_transition[buffer.sample(4).indices].all()
    assert len(buffer.rank_cdf) > storage.capacity
    np.testing.assert_array_equal(buffer.rank_cdf[: len(table)], table)  # the table grew, its entries stayed
    terms = np.arange(1, len(buffer.rank_cdf) + 1, dtype=np.float64) ** -buffer.alpha
    np.testing.assert_allclose(buffer.rank_cdf, np.cumsum(terms), rtol=1e-12)
