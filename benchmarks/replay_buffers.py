"""Replay buffers: memory per transition with the h = 41 history, and cost per minibatch.

Memory: bytes held per stored transition at capacity 10^6, state of 8 floats, 2 actions, h = 41
(the default spec at dt = 0.1 s), against storing the stacked s^h and s'^h per transition.
Cost: sample(256) (slot choice + rebuilding s^h, s'^h) and update_priorities(256) for uniform,
PER and RPER at 10^5 and 10^6 stored transitions (``--quick``: 10^4), and the RPER full re-sort
done every K updates. Run: ``python -m benchmarks.replay_buffers [--quick]``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial

import numpy as np

from benchmarks.report import Size, argument_parser, write_report
from pomsrl.agents.config import ReplayConfig
from pomsrl.agents.replay import ReplayBuffer, make_buffer

STATE, ACTIONS, H, BATCH = 8, 2, 41, 256
EPISODE = 500  # steps per synthetic episode
STORED = Size(full=(10**5, 10**6), quick=(10**4,))
"""Transitions stored before timing."""
REPEATS = Size(full=(50, 3), quick=(10, 1))
"""Timed calls of sample / update_priorities, and of the re-sort."""


def _filled(kind: str, n: int):
    buffer = make_buffer(
        ReplayConfig(kind=kind, capacity=n + n // EPISODE + 2), (STATE,), ACTIONS, H, seed=0, beta_steps=10**6
    )
    rng = np.random.default_rng(0)
    states = rng.standard_normal((EPISODE + 1, STATE)).astype(np.float32)
    action = np.zeros(ACTIONS, dtype=np.float32)
    rewards, rhos = rng.standard_normal(EPISODE), rng.standard_normal(EPISODE)
    started = time.perf_counter()
    for i in range(n):
        t = i % EPISODE
        buffer.add(states[t], action, rewards[t], states[t + 1], False, t == EPISODE - 1, rhos[t])
    add_us = (time.perf_counter() - started) / n * 1e6
    for start in range(0, n, 4096):  # give every transition a real priority
        slots = buffer.storage.valid_slots()[start : start + 4096]
        buffer.update_priorities(slots, rng.standard_normal(len(slots)))
    return buffer, add_us


def _sample_and_update(buffer: ReplayBuffer, rng: np.random.Generator) -> None:
    batch = buffer.sample(BATCH)
    buffer.update_priorities(batch.indices, rng.standard_normal(BATCH))


def _time(function: Callable[[], object], repeats: int) -> float:
    function()
    started = time.perf_counter()
    for _ in range(repeats):
        function()
    return (time.perf_counter() - started) / repeats * 1e3


def main(quick: bool = False) -> None:
    calls, resorts = REPEATS(quick)
    rows = []
    stacked_bytes = 2 * H * STATE * 4  # s^h and s'^h as float32, per transition
    rng = np.random.default_rng(1)
    for n in STORED(quick):
        for kind in ("uniform", "per", "rper"):
            buffer, add_us = _filled(kind, n)
            if kind == "rper":
                buffer.resort()
            # partial binds this iteration's buffer (a closure would read the loop variable late)
            sample_ms = _time(partial(buffer.sample, BATCH), calls)
            update_ms = _time(partial(_sample_and_update, buffer, rng), calls) - sample_ms
            row = {
                "kind": kind,
                "n": n,
                "bytes_per_transition": buffer.nbytes() / len(buffer),
                "MiB_total": buffer.nbytes() / 2**20,
                "add_us": add_us,
                "sample_ms": sample_ms,
                "update_ms": max(update_ms, 0.0),
                "resort_ms": _time(buffer.resort, resorts) if kind == "rper" else float("nan"),
            }
            rows.append(row)
            del buffer
    write_report(
        "replay_buffers",
        rows,
        quick=quick,
        state_floats=STATE,
        history=H,
        batch=BATCH,
        stacked_bytes_per_transition=stacked_bytes,
    )


if __name__ == "__main__":
    main(**vars(argument_parser(__doc__).parse_args()))
