"""One minibatch from each of several buffers, stacked as (K, B, ...): the input of a packed update.

K seeds trained in one process each keep their own buffer (and its own generator). Sampling
them as ``np.stack([b.sample(B) ... ])`` copies every field twice: each buffer builds its batch,
then the stack copies it into the (K, B, ...) arrays. :func:`sample_stacked` lets each buffer
choose its slots exactly as its :meth:`~pomsrl.agents.replay.base.ReplayBuffer.sample` would (the
same draws from its generator, the same bookkeeping), then writes each buffer's gather straight
into its rows of the stacked arrays (``TransitionStorage.gather(..., out=...)``). The result is
bit-for-bit the stack of the K sequential samples, and every buffer is left as after its own
``sample`` (``tests/agents/test_stacked.py``); it saves the stack's copy (at h = 41, 256
transitions, 2e5 stored: 15-20 % of the K samples' time, ``python -m benchmarks.replay_buffers``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pomsrl.agents.errors import ReplayError
from pomsrl.agents.replay.base import ReplayBuffer, ReplaySample
from pomsrl.agents.replay.storage import Transitions


def sample_stacked(buffers: Sequence[ReplayBuffer], batch_size: int) -> ReplaySample:
    """``batch_size`` transitions from every buffer, each field stacked as (K, B, ...).

    Equal to stacking ``[buffer.sample(batch_size) for buffer in buffers]`` field by field, with
    the same effect on each buffer. The buffers must produce batches of one layout (history,
    n-step, state and action sizes); their kinds, capacities and lanes may differ.
    """
    if not buffers:
        raise ReplayError("sample_stacked needs at least one buffer")
    first = buffers[0].storage
    layout = (first.history, first.n_step > 1, first.state_shape, first.action_dim)
    for buffer in buffers:
        storage = buffer.storage
        if (storage.history, storage.n_step > 1, storage.state_shape, storage.action_dim) != layout:
            raise ReplayError(
                "sample_stacked: the buffers' batches differ in layout (history, n-step, state or action size)"
            )
        if len(buffer) == 0:
            raise ReplayError("cannot sample from an empty replay buffer: add transitions first")
    k, width = len(buffers), first.history * int(np.prod(first.state_shape, dtype=np.int64))
    stacked = Transitions(
        observations=np.empty((k, batch_size, width), dtype=np.float32),
        actions=np.empty((k, batch_size, first.action_dim), dtype=np.float32),
        rewards=np.empty((k, batch_size), dtype=np.float32),
        next_observations=np.empty((k, batch_size, width), dtype=np.float32),
        terminated=np.empty((k, batch_size), dtype=np.float32),
        rho=np.empty((k, batch_size), dtype=np.float32),
        discounts=np.empty((k, batch_size), dtype=np.float32) if first.n_step > 1 else None,
    )
    indices = np.empty((k, batch_size), dtype=np.int64)
    weights = np.empty((k, batch_size), dtype=np.float32)
    for member, buffer in enumerate(buffers):
        slots, member_weights = buffer._select(batch_size)
        rows = Transitions(
            observations=stacked.observations[member],
            actions=stacked.actions[member],
            rewards=stacked.rewards[member],
            next_observations=stacked.next_observations[member],
            terminated=stacked.terminated[member],
            rho=stacked.rho[member],
            discounts=None if stacked.discounts is None else stacked.discounts[member],
        )
        buffer.storage.gather(slots, out=rows)
        indices[member], weights[member] = slots, member_weights
    return ReplaySample(**stacked._asdict(), indices=indices, weights=weights)
