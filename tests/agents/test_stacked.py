"""sample_stacked: K buffers sampled into one (K, B, ...) batch, bit-for-bit the stack of K sample() calls."""

import numpy as np
import pytest

from pomsrl.agents.config import ReplayConfig
from pomsrl.agents.errors import ReplayError
from pomsrl.agents.packed import stack_samples
from pomsrl.agents.replay import ReplaySample, make_buffer, sample_stacked

CONFIGS = {
    "uniform": {"kind": "uniform"},
    "per": {"kind": "per"},
    "rper": {"kind": "rper", "resort_every": 5},
    "rper-printed": {"kind": "rper", "priority": "inverse-score", "score_norm": "printed", "resort_every": 5},
}


def _buffers(kind: str, n_step: int, seeds: list[int], capacity: int = 120, history: int = 3):
    """Buffers of one config, filled with the same transitions (past capacity: evictions), one seed each."""
    cfg = ReplayConfig(capacity=capacity, n_step=n_step, alpha=0.7, beta0=0.5, **CONFIGS[kind])
    buffers = [make_buffer(cfg, (2,), 1, history, seed=seed, beta_steps=50, lanes=2, gamma=0.9) for seed in seeds]
    rng = np.random.default_rng(0)
    for i in range(200):
        state, after, action = rng.standard_normal(2), rng.standard_normal(2), rng.standard_normal(1)
        ended = rng.random() < 0.05
        for buffer in buffers:
            buffer.add(state, action, 0.1 * i, after, ended, False, 0.01 * i, lane=i % 2)
    return buffers


@pytest.mark.parametrize("n_step", [1, 3])
@pytest.mark.parametrize("kind", sorted(CONFIGS))
def test_stacked_sample_equals_the_stack_of_sequential_samples(kind, n_step):
    seeds = [3, 11, 5]
    alone, together = _buffers(kind, n_step, seeds), _buffers(kind, n_step, seeds)
    rng = np.random.default_rng(1)
    for _ in range(12):  # with updates in between: re-sorts, stale entries, compactions
        expected = stack_samples([buffer.sample(16) for buffer in alone])
        batch = sample_stacked(together, 16)
        for name in ReplaySample._fields:
            want, got = getattr(expected, name), getattr(batch, name)
            if want is None:
                assert got is None, name
            else:
                assert got.dtype == want.dtype and got.shape == want.shape, name
                np.testing.assert_array_equal(got, want, err_msg=name)
        td = rng.standard_normal((len(seeds), 16))
        for member, (a, b) in enumerate(zip(alone, together)):
            a.update_priorities(expected.indices[member], td[member])
            b.update_priorities(batch.indices[member], td[member])
    for a, b in zip(alone, together):  # each buffer's generator and counters moved as by its own sample()
        assert a.rng.bit_generator.state == b.rng.bit_generator.state
        assert getattr(a, "samples", None) == getattr(b, "samples", None)


def test_buffers_of_different_kinds_and_capacities_stack_when_their_batches_match():
    mixed = [_buffers("per", 1, [0])[0], _buffers("rper", 1, [1], capacity=90)[0], _buffers("uniform", 1, [2])[0]]
    batch = sample_stacked(mixed, 8)
    assert batch.observations.shape == (3, 8, 3 * 2) and batch.indices.shape == (3, 8)


def test_mismatched_layouts_and_empty_buffers_are_refused():
    with pytest.raises(ReplayError, match="layout"):
        sample_stacked([_buffers("per", 1, [0])[0], _buffers("per", 1, [0], history=2)[0]], 8)
    with pytest.raises(ReplayError, match="layout"):
        sample_stacked([_buffers("per", 1, [0])[0], _buffers("per", 3, [0])[0]], 8)
    empty = make_buffer(ReplayConfig(kind="per", capacity=50), (2,), 1, 3, seed=0, beta_steps=10)
    with pytest.raises(ReplayError, match="empty"):
        sample_stacked([_buffers("per", 1, [0])[0], empty], 8)
    with pytest.raises(ReplayError, match="at least one"):
        sample_stacked([], 8)


def test_gather_into_checks_its_arrays():
    buffer = _buffers("uniform", 3, [0])[0]
    slots = buffer.sample(4).indices
    full = buffer.storage.gather(slots)
    rows = type(full)(*(None if field is None else np.empty_like(field) for field in full))
    filled = buffer.storage.gather(slots, out=rows)
    for name in full._fields:
        np.testing.assert_array_equal(getattr(filled, name), getattr(full, name), err_msg=name)
    strided = rows._replace(observations=np.empty((4, 2 * full.observations.shape[1]), np.float32)[:, ::2])
    with pytest.raises(ReplayError, match="C-contiguous"):
        buffer.storage.gather(slots, out=strided)
    with pytest.raises(ReplayError, match="discounts"):
        buffer.storage.gather(slots, out=rows._replace(discounts=None))
