"""Replay buffers: memory per transition, cost per call, a full ring in the shipped layout, K buffers.

Memory: bytes held per stored transition (state of 8 floats, 2 actions), against storing the
stacked s^h and s'^h (h = 41, the default spec at dt = 0.1 s) per transition.

Calls, for uniform, PER and RPER at 10^4, 10^5 and 10^6 stored transitions (``--quick``: 10^4)
and h = 1 and 41: ``add`` (mean over filling the buffer, no update in between: RPER's fresh
segment holds every transition), ``sample(256)`` from an order just re-sorted, and a run of
sample(256) + update_priorities(256) cycles over whole re-sort periods (the RPER re-sort every
100 updates and its compactions amortised; ``sample_in_cycle_ms`` includes the compactions),
plus the RPER full re-sort alone.

Full ring: the shipped training layout (4 lanes, n_step = 3, h = 41, episodes of 300 steps) after
the ring has turned over, one vector step (4 adds, 2 sample + update) at a time: ms per update,
adds included, and RPER compactions per update (a compaction whenever stale entries make the
ranking longer than the capacity: every few updates once the ring is full).

K buffers (10^5 stored each, ``--quick``: 10^4): K = 1, 2, 5, 10 buffers of K seeds sampled as K
``sample`` calls, those stacked into (K, B, ...) with np.stack (the packed trainer's input), and
:func:`~pomsrl.agents.replay.sample_stacked` (the same batch, bit for bit, gathered straight into
the stacked arrays); and K sample + update_priorities cycles (re-sorts amortised). Measured
last, with freed heap memory kept in the process as the packed trainer keeps it (glibc
``mallopt``, as ``agents.packed.retain_freed_memory``): otherwise every call of K = 10 at h = 41
page-faults its megabytes of fresh batch arrays back in, which the trainer does not pay (7 ms
against 2.3 ms).

Times are medians over blocks of calls (the machine is shared). Run:
``python -m benchmarks.replay_buffers [--quick]``.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np

from benchmarks.report import Size, argument_parser, format_table, write_report
from pomsrl.agents.config import ReplayConfig
from pomsrl.agents.packed import retain_freed_memory, stack_samples
from pomsrl.agents.replay import ReplayBuffer, make_buffer, sample_stacked

STATE, ACTIONS, BATCH = 8, 2, 256
HISTORIES = (1, 41)
EPISODE = 500  # steps per synthetic episode
KINDS = ("uniform", "per", "rper")
STORED = Size(full=(10**4, 10**5, 10**6), quick=(10**4,))
"""Transitions stored before timing the calls."""
BLOCKS = Size(full=5, quick=2)
"""Timed blocks per measurement (the median is reported)."""
SAMPLES_PER_BLOCK = Size(full=50, quick=10)
CYCLE_BLOCK = 100
"""sample + update cycles per block: one RPER re-sort period (``resort_every``)."""
RING = Size(full=(200_000,), quick=(20_000,))
"""Capacities of the full-ring runs (the shipped capacity is 2e5)."""
RING_LANES, RING_EPISODE, RING_STEPS = 4, 300, Size(full=200, quick=40)
PACKS = Size(full=(1, 2, 5, 10), quick=(1, 2))
PACK_STORED = Size(full=10**5, quick=10**4)


def _median_ms(function: Callable[[int], object], blocks: int, per_block: int) -> float:
    """Median over blocks of the time per call; ``function(i)`` gets the call's number."""
    function(-1)
    times, i = [], 0
    for _ in range(blocks):
        started = time.perf_counter()
        for _ in range(per_block):
            function(i)
            i += 1
        times.append((time.perf_counter() - started) / per_block * 1e3)
    return statistics.median(times)


def _filled(kind: str, n: int, history: int, seed: int = 0) -> tuple[ReplayBuffer, float]:
    buffer = make_buffer(
        ReplayConfig(kind=kind, capacity=n + n // EPISODE + 2), (STATE,), ACTIONS, history, seed=seed, beta_steps=10**6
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
    if kind == "rper":
        buffer.resort()  # type: ignore[attr-defined]
    return buffer, add_us


def _calls(quick: bool) -> list[dict[str, object]]:
    rows = []
    td = np.random.default_rng(1).standard_normal((64, BATCH))
    for n in STORED(quick):
        for history in HISTORIES:
            for kind in KINDS:
                buffer, add_us = _filled(kind, n, history)
                sample_ms = _median_ms(lambda i, b=buffer: b.sample(BATCH), BLOCKS(quick), SAMPLES_PER_BLOCK(quick))
                spent = [0.0, 0.0]

                def cycle(i: int, b: ReplayBuffer = buffer, spent: list[float] = spent) -> None:
                    started = time.perf_counter()
                    batch = b.sample(BATCH)
                    sampled = time.perf_counter()
                    b.update_priorities(batch.indices, td[i % 64])
                    spent[0] += sampled - started
                    spent[1] += time.perf_counter() - sampled

                cycle_ms = _median_ms(cycle, BLOCKS(quick), CYCLE_BLOCK)
                calls = BLOCKS(quick) * CYCLE_BLOCK + 1
                resort = getattr(buffer, "resort", None)
                rows.append(
                    {
                        "kind": kind,
                        "n": n,
                        "h": history,
                        "bytes_per_transition": buffer.nbytes() / len(buffer),
                        "MiB_total": buffer.nbytes() / 2**20,
                        "add_us": add_us,
                        "sample_ms": sample_ms,
                        "sample_in_cycle_ms": spent[0] / calls * 1e3,
                        "update_ms": spent[1] / calls * 1e3,
                        "cycle_ms": cycle_ms,
                        "resort_ms": _median_ms(lambda i, r=resort: r(), 3, 1) if resort else float("nan"),
                    }
                )
                del buffer
    return rows


def _full_ring(quick: bool) -> list[dict[str, object]]:
    rows = []
    rng = np.random.default_rng(2)
    states = rng.standard_normal((1001, STATE)).astype(np.float32)
    actions = rng.standard_normal((1000, ACTIONS)).astype(np.float32)
    rewards, td = rng.standard_normal(1001), rng.standard_normal((97, BATCH))
    for capacity in RING(quick):
        for kind in KINDS:
            cfg = ReplayConfig(kind=kind, capacity=capacity, n_step=3, alpha=0.7, beta0=0.5)
            buffer = make_buffer(cfg, (STATE,), ACTIONS, 41, seed=0, beta_steps=10**6, lanes=RING_LANES, gamma=0.99)

            def step(i: int, b: ReplayBuffer = buffer) -> None:
                for lane in range(RING_LANES):
                    j = (RING_LANES * i + lane) % 1000
                    ended = (i + 75 * lane) % RING_EPISODE == RING_EPISODE - 1
                    b.add(states[j], actions[j], rewards[j], states[j + 1], False, ended, rewards[j + 1], lane=lane)

            turned = capacity // RING_LANES + 2000
            for i in range(turned):  # past capacity, with a light update rate: a ring that has turned over
                step(i)
                if i > 1250 and i % 10 == 0:
                    buffer.update_priorities(buffer.sample(BATCH).indices, td[i % 97])
            compactions = [0]
            order = getattr(buffer, "order", None)
            if order is not None:
                compact = order.compact

                def counted(compact: Callable[[], None] = compact, compactions: list[int] = compactions) -> None:
                    compactions[0] += 1
                    compact()

                order.compact = counted

            def vector_step(
                i: int, b: ReplayBuffer = buffer, step: Callable[[int], None] = step, turned: int = turned
            ) -> None:
                step(turned + 1 + i)
                for g in range(2):
                    b.update_priorities(b.sample(BATCH).indices, td[(2 * i + g) % 97])

            blocks, per_block = BLOCKS(quick), RING_STEPS(quick)
            ms = _median_ms(vector_step, blocks, per_block) / 2
            updates = 2 * (blocks * per_block + 1)
            rows.append(
                {
                    "kind": kind,
                    "capacity": capacity,
                    "h": 41,
                    "n_step": 3,
                    "lanes": RING_LANES,
                    "update_ms": ms,
                    "compactions_per_update": compactions[0] / updates if order is not None else float("nan"),
                }
            )
            del buffer
    return rows


def _packs(quick: bool) -> list[dict[str, object]]:
    rows = []
    retained = retain_freed_memory()
    n, sizes = PACK_STORED(quick), PACKS(quick)
    td = np.random.default_rng(3).standard_normal((64, BATCH))
    for history in HISTORIES:
        for kind in KINDS:
            base, _ = _filled(kind, n, history)
            state = base.state_dict()
            members = []
            for seed in range(max(sizes)):  # the same transitions, a generator per seed
                member = make_buffer(
                    ReplayConfig(kind=kind, capacity=n + n // EPISODE + 2), (STATE,), ACTIONS, history, seed, 10**6
                )
                member.load_state_dict(state)
                member.rng = np.random.default_rng(seed)
                members.append(member)
            del base
            blocks, per_block = BLOCKS(quick), SAMPLES_PER_BLOCK(quick) // 2
            for k in sizes:
                pack = members[:k]

                def cycle(i: int, pack: list[ReplayBuffer] = pack) -> None:
                    for member in pack:
                        member.update_priorities(member.sample(BATCH).indices, td[i % 64])

                rows.append(
                    {
                        "kind": kind,
                        "h": history,
                        "K": k,
                        "n_each": n,
                        "K_samples_ms": _median_ms(lambda i, p=pack: [m.sample(BATCH) for m in p], blocks, per_block),
                        "K_samples_stacked_ms": _median_ms(
                            lambda i, p=pack: stack_samples([m.sample(BATCH) for m in p]), blocks, per_block
                        ),
                        "sample_stacked_ms": _median_ms(lambda i, p=pack: sample_stacked(p, BATCH), blocks, per_block),
                        "K_cycles_ms": _median_ms(cycle, blocks, CYCLE_BLOCK),
                        "heap_retained": retained,
                    }
                )
            del members
    return rows


def main(quick: bool = False) -> None:
    stacked_bytes = 2 * 41 * STATE * 4  # s^h and s'^h as float32 at h = 41, per transition
    calls, ring = _calls(quick), _full_ring(quick)
    packs = _packs(quick)  # last: it changes the process's malloc settings
    for title, table in (("full ring, shipped layout", ring), ("K buffers", packs)):
        print(f"-- {title} --")
        print(format_table(table))
    write_report(
        "replay_buffers",
        calls,
        quick=quick,
        state_floats=STATE,
        batch=BATCH,
        stacked_bytes_per_transition_h41=stacked_bytes,
        full_ring=ring,
        packs=packs,
    )


if __name__ == "__main__":
    main(**vars(argument_parser(__doc__).parse_args()))
