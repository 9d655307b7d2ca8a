"""h-history rebuilt by index (replay and acting path) against a naive oracle that keeps lists."""

import numpy as np
import pytest

from pomsrl.agents.errors import ReplayError
from pomsrl.agents.history import RollingHistory
from pomsrl.agents.replay import TransitionStorage, UniformReplay


def _naive_stack(episode_states: list[np.ndarray], t: int, h: int) -> np.ndarray:
    """s^h_t by definition: the last h states up to t, the first state repeated before the start."""
    return np.concatenate([episode_states[max(0, k)] for k in range(t - h + 1, t + 1)])


@pytest.mark.parametrize("h", [1, 3, 7])
def test_replay_rebuilds_histories_at_episode_boundaries(h):
    rng = np.random.default_rng(h)
    capacity = 500  # large enough that nothing is evicted
    buffer = UniformReplay(TransitionStorage(capacity, (2,), 1, history=h), seed=0)
    expected = {}
    for episode in range(12):
        length = int(rng.integers(1, 15))  # includes 1-step episodes
        states = [rng.standard_normal(2).astype(np.float32) for _ in range(length + 1)]
        for t in range(length):
            terminated = t == length - 1 and episode % 2 == 0
            truncated = t == length - 1 and not terminated
            action = rng.standard_normal(1).astype(np.float32)
            slot = buffer.add(states[t], action, float(t), states[t + 1], terminated, truncated, rho=0.5 * t)
            expected[slot] = (_naive_stack(states, t, h), action, t, _naive_stack(states, t + 1, h), terminated)
    slots = np.array(sorted(expected))
    batch = buffer.storage.gather(slots)
    for row, slot in enumerate(slots):
        obs, action, reward, next_obs, terminated = expected[slot]
        np.testing.assert_array_equal(batch.observations[row], obs)
        np.testing.assert_array_equal(batch.next_observations[row], next_obs)
        np.testing.assert_array_equal(batch.actions[row], action)
        assert batch.rewards[row] == reward and batch.rho[row] == pytest.approx(0.5 * reward)
        assert batch.terminated[row] == float(terminated)
    assert len(buffer) == len(expected)


def test_wrapped_ring_pads_with_the_oldest_stored_state():
    h, capacity = 4, 10
    storage = TransitionStorage(capacity, (1,), 1, history=h)
    states = [np.array([float(k)]) for k in range(31)]
    for t in range(30):  # one long episode: the ring wraps three times
        storage.add(states[t], np.zeros(1), 0.0, states[t + 1], False, False, 0.0)
    valid = storage.valid_slots()
    assert len(valid) == capacity - 1  # the newest slot holds the pending next state
    batch = storage.gather(valid)
    oldest = 30 - capacity + 1  # the oldest state still stored
    for row in range(len(valid)):
        t = int(batch.observations[row][-1])
        wanted = [max(k, oldest) for k in range(t - h + 1, t + 1)]
        np.testing.assert_array_equal(batch.observations[row], wanted)
        np.testing.assert_array_equal(batch.next_observations[row], [max(k, oldest) for k in range(t - h + 2, t + 2)])


def test_gather_refuses_slots_without_a_transition():
    storage = TransitionStorage(8, (1,), 1, history=2)
    storage.add(np.zeros(1), np.zeros(1), 0.0, np.ones(1), True, False, 0.0)
    with pytest.raises(ReplayError, match="hold no stored transition"):
        storage.gather(np.array([1]))


def test_rolling_history_matches_the_naive_stack():
    rng = np.random.default_rng(5)
    h = 5
    rolling = RollingHistory((3,), h, n=2)
    other = rng.standard_normal(3).astype(np.float32)
    rolling.reset(1, other)
    for _ in range(4):
        states = [rng.standard_normal(3).astype(np.float32) for _ in range(int(rng.integers(1, 12)))]
        rolling.reset(0, states[0])
        np.testing.assert_array_equal(rolling.stacked()[0], _naive_stack(states, 0, h))
        for t in range(1, len(states)):
            rolling.push(states[t][None], np.array([0]))
            np.testing.assert_array_equal(rolling.stacked()[0], _naive_stack(states, t, h))
        np.testing.assert_array_equal(rolling.stacked()[1], np.tile(other, h))  # the other row is left alone


@pytest.mark.parametrize(("n", "capacity"), [(3, 600), (5, 600), (4, 90)])
def test_n_step_transitions_match_sums_over_each_episode(n, capacity):
    """Two lanes of episodes that terminate, hit the time limit or are still running; with
    capacity 90 the rings wrap, so some episodes lost their first states."""
    gamma, h, lanes = 0.9, 3, 2
    rng = np.random.default_rng(n)
    storage = TransitionStorage(capacity, (1,), 1, history=h, lanes=lanes, n_step=n, gamma=gamma)
    lane_capacity = capacity // lanes
    position = [0] * lanes  # absolute position of the next state of each lane, as the storage counts
    episodes = []
    for episode in range(20):
        lane = episode % lanes
        running = episode >= 18  # the last episode of each lane does not end
        length = int(rng.integers(1, 12))
        terminated = not running and bool(rng.integers(2))
        states = [np.array([rng.standard_normal()], dtype=np.float32) for _ in range(length + 1)]
        rewards = [float(r) for r in rng.standard_normal(length)]
        slots = []
        for t in range(length):
            end = t == length - 1 and not running
            slots.append(
                storage.add(states[t], np.zeros(1), rewards[t], states[t + 1], end and terminated, end, 0.0, lane)[0]
            )
        episodes.append((lane, position[lane], states, rewards, terminated, slots))
        position[lane] += length + (0 if running else 1)
    expected = {}
    for lane, first, states, rewards, terminated, slots in episodes:
        newest = position[lane]  # the newest written position of the lane (its running episode's state)
        oldest = max(0, newest - lane_capacity + 1 - first)  # the episode's first state still stored
        for t, slot in enumerate(slots):
            if first + t <= newest - lane_capacity:
                continue  # overwritten by a later state
            m = min(n, len(rewards) - t)
            padded = [states[max(k, oldest)] for k in range(t + m - h + 1, t + m + 1)]
            ends_episode = t + m == len(rewards) and terminated
            expected[slot] = (sum(gamma**k * rewards[t + k] for k in range(m)), ends_episode, padded, gamma**m)
    slots = np.array(sorted(expected))
    np.testing.assert_array_equal(slots, storage.valid_slots())
    batch = storage.gather(slots)
    for row, slot in enumerate(slots):
        reward, terminated, next_stack, discount = expected[slot]
        assert batch.rewards[row] == pytest.approx(reward, abs=1e-5)
        assert batch.terminated[row] == float(terminated)
        assert batch.discounts is not None and batch.discounts[row] == pytest.approx(discount)
        np.testing.assert_array_equal(batch.next_observations[row], np.concatenate(next_stack))


def test_n_step_transitions_stop_at_the_newest_state_of_an_episode_longer_than_the_ring():
    n, capacity, gamma = 4, 10, 0.5
    storage = TransitionStorage(capacity, (1,), 1, history=1, n_step=n, gamma=gamma)
    for t in range(30):  # one running episode: state t at position t, reward t
        storage.add(np.array([float(t)]), np.zeros(1), float(t), np.array([t + 1.0]), False, False, 0.0)
    batch = storage.gather(storage.valid_slots())
    for row, start in enumerate(batch.observations[:, 0].astype(int)):
        m = min(n, 30 - start)  # the slots past position 30 still hold the previous lap's transitions
        assert batch.rewards[row] == pytest.approx(sum(gamma**k * (start + k) for k in range(m)))
        assert batch.next_observations[row, 0] == start + m
    middle = storage.gather(storage.valid_slots()[:2])  # a batch whose every transition has all n steps
    np.testing.assert_array_equal(middle.next_observations[:, 0], middle.observations[:, 0] + n)


def test_one_step_storage_reports_no_discounts_and_n_step_is_checked():
    storage = TransitionStorage(8, (1,), 1, history=1)
    storage.add(np.zeros(1), np.zeros(1), 1.0, np.ones(1), False, False, 0.0)
    storage.add(np.ones(1), np.zeros(1), 2.0, np.ones(1), False, False, 0.0)
    assert storage.gather(np.array([0])).discounts is None  # the update keeps the scalar gamma
    with pytest.raises(ReplayError, match="n_step must be >= 1"):
        TransitionStorage(8, (1,), 1, history=1, n_step=0)
