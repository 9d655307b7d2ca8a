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
