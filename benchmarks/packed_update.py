"""Cost per member of K seeds' DDPG updates: K single agents one after the other, or one PackedDDPG.

Issue 26: one process training K runs of the same config. Each cell times, in the same process
and interleaved round by round (so that load from other processes hits both alike), K single
:class:`DDPG` agents each making an update on its own minimibatch, one after the other, and a
:class:`PackedDDPG` of the same K members making one packed update on those K minibatches. The
agent is the shipped car-following one (64x64 networks, twin critics, target noise, policy delay
2, gradient clipping, batch 256), one torch thread, at ddpg's input (h = 1, 8 inputs) and
pom-sddpg's (h = 41, 328 inputs), read whole ("dense") or through the "pool" history encoder
(``agent.history_encoder``: block means, networks on 88 inputs, ``net inputs``). Reported:
milliseconds per member update (median over the rounds) and their ratio, the speed-up;
``stack`` is what :func:`stack_samples` adds per member when K separate buffers' minibatches
are stacked for the pack.
Run: ``python -m benchmarks.packed_update [--quick]``.
"""

from __future__ import annotations

import copy
import dataclasses
import statistics
import time

import numpy as np
import torch

from benchmarks.report import Size, argument_parser, write_report
from pomsrl.agents.config import AgentConfig, load_config
from pomsrl.agents.ddpg import DDPG, make_history_encoding
from pomsrl.agents.packed import PackedDDPG, member_generator, stack_samples
from pomsrl.agents.replay import ReplaySample
from pomsrl.carfollowing.defaults import config_file

STATE, ACTIONS, BATCH = 8, 2, 256
CASES = ((1, "dense"), (41, "dense"), (41, "pool"))
"""(h, agent.history_encoder) of each row group."""
MEMBERS = Size(full=(1, 2, 5, 10), quick=(1, 2))
WARM_UP = Size(full=10, quick=1)
"""Updates of every agent and the pack before timing."""
ROUNDS = Size(full=7, quick=1)
"""Interleaved rounds (singles, then pack) per cell; the median is reported."""
UPDATES = Size(full=30, quick=2)
"""Updates per agent (and pack updates) in one timed block of a round."""


def _minibatch(rng: np.random.Generator, obs_dim: int) -> ReplaySample:
    def floats(*shape: int) -> np.ndarray:
        return rng.normal(size=shape).astype(np.float32)

    return ReplaySample(
        floats(BATCH, obs_dim),
        rng.uniform(-1, 1, (BATCH, ACTIONS)).astype(np.float32),
        floats(BATCH),
        floats(BATCH, obs_dim),
        (rng.random(BATCH) < 0.05).astype(np.float32),
        floats(BATCH),
        np.arange(BATCH),
        rng.uniform(0.2, 1.0, BATCH).astype(np.float32),
        (0.99 ** rng.integers(1, 4, BATCH)).astype(np.float32),  # the shipped config's 3-step returns
    )


def _cell(cfg: AgentConfig, obs_dim: int, count: int, quick: bool) -> dict[str, float]:
    singles, generators = [], []
    for seed in range(count):
        torch.manual_seed(seed)
        singles.append(DDPG(obs_dim, ACTIONS, cfg))
        generators.append(member_generator())
    pack = PackedDDPG.from_members([copy.deepcopy(agent) for agent in singles], generators)
    rng = np.random.default_rng(0)
    samples = [_minibatch(rng, obs_dim) for _ in range(count)]
    stacked = stack_samples(samples)
    updates = UPDATES(quick)
    for _ in range(WARM_UP(quick)):
        pack.update(stacked)
        for agent, sample in zip(singles, samples):
            agent.update(sample)
    single_ms, packed_ms, stack_ms = [], [], []
    for _ in range(ROUNDS(quick)):
        started = time.perf_counter()
        for _ in range(updates):
            for agent, sample in zip(singles, samples):
                agent.update(sample)
        single_ms.append((time.perf_counter() - started) / (updates * count) * 1e3)
        started = time.perf_counter()
        for _ in range(updates):
            pack.update(stacked)
        packed_ms.append((time.perf_counter() - started) / (updates * count) * 1e3)
        started = time.perf_counter()
        for _ in range(updates):
            stack_samples(samples)
        stack_ms.append((time.perf_counter() - started) / (updates * count) * 1e3)
    single, packed = statistics.median(single_ms), statistics.median(packed_ms)
    return {
        "single ms/member": single,
        "packed ms/member": packed,
        "speed-up": single / packed,
        "packed ms/update": packed * count,
        "stack ms/member": statistics.median(stack_ms),
    }


def main(quick: bool = False) -> None:
    cfg = load_config(config_file("car_following"), algo="ddpg").agent
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    rows = []
    try:
        for history, encoder in CASES:
            case = dataclasses.replace(cfg, history=history, history_encoder=encoder)
            obs_dim = STATE * history
            encoding = make_history_encoding(case, obs_dim, history)
            width = obs_dim if encoding is None else encoding.width
            for count in MEMBERS(quick):
                row: dict[str, object] = {
                    "h": history,
                    "encoder": encoder,
                    "inputs": obs_dim,
                    "net inputs": width,
                    "K": count,
                }
                row.update(_cell(case, obs_dim, count, quick))
                rows.append(row)
    finally:
        torch.set_num_threads(before)
    write_report(
        "packed_update",
        rows,
        quick=quick,
        batch=BATCH,
        rounds=ROUNDS(quick),
        updates_per_round=UPDATES(quick),
        threads=1,
        agent="carfollowing/configs/car_following.toml (ddpg)",
    )


if __name__ == "__main__":
    main(**vars(argument_parser(__doc__).parse_args()))
