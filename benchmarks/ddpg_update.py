"""Cost of one DDPG update with the shipped car-following agent, by batch size, input and threads.

Training time is mostly updates (about three quarters of a 300k-step ddpg run), so this is
the number a faster schedule has to beat. One update = the critics' step and, every
``policy_delay`` updates, the actor's step and the target update, on a fixed random minibatch.
Inputs: one state (h = 1, ddpg) and the h = 41 history of pom-sddpg. Threads: torch's
intra-op threads (runs use one, so that two runs share the two cores).

A second table (``ddpg_update_encoders``) compares the history encoders of pom-sddpg's input
(``agent.history_encoder``) at h = 41 states of 8 entries, batch 256, one thread: ms per update
measured side by side (the encoders take turns, round after round, so that a load on the machine
falls on all of them alike; "x dense" is the median of the rounds' time ratios) and the
floating-point operations of an update's matrix products as ``torch.utils.flop_counter`` counts
them, forward and backward (the "pool" encoder's block means add 0.2 MFLOP of additions).
Run: ``python -m benchmarks.ddpg_update [--quick]``.
"""

from __future__ import annotations

import dataclasses
import statistics
import time

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from benchmarks.report import Size, argument_parser, write_report
from pomsrl.agents.choices import HISTORY_ENCODERS
from pomsrl.agents.config import AgentConfig, load_config
from pomsrl.agents.ddpg import DDPG
from pomsrl.agents.replay import ReplaySample
from pomsrl.carfollowing.defaults import config_file

STATE, ACTIONS = 8, 2
HISTORIES = (1, 41)
BATCHES = (128, 256, 512)
THREADS = (1, 2)
UPDATES = Size(full=(100, 600), quick=(2, 5))
"""Warm-up and timed updates per cell."""
ENCODER_HISTORY, ENCODER_BATCH = 41, 256
ENCODER_ROUNDS = Size(full=15, quick=1)
"""Rounds of the encoder comparison; each times every encoder once, over UPDATES' timed count / 3."""


def _minibatch(size: int, obs_dim: int) -> ReplaySample:
    rng = np.random.default_rng(0)

    def floats(*shape: int) -> np.ndarray:
        return rng.normal(size=shape).astype(np.float32)

    return ReplaySample(
        floats(size, obs_dim),
        rng.uniform(-1, 1, (size, ACTIONS)).astype(np.float32),
        floats(size),
        floats(size, obs_dim),
        np.zeros(size, np.float32),
        floats(size),
        np.arange(size),
        np.ones(size, np.float32),
    )


def _ms_per_update(agent_config: AgentConfig, history: int, batch: int, warm_up: int, timed: int) -> float:
    agent = DDPG(STATE * history, ACTIONS, dataclasses.replace(agent_config, batch_size=batch))
    sample = _minibatch(batch, STATE * history)
    for _ in range(warm_up):
        agent.update(sample)
    return _timed_ms(agent, sample, timed)


def _timed_ms(agent: DDPG, sample: ReplaySample, updates: int) -> float:
    started = time.perf_counter()
    for _ in range(updates):
        agent.update(sample)
    return (time.perf_counter() - started) / updates * 1e3


def _mflop_per_update(agent: DDPG, sample: ReplaySample) -> float:
    """Matrix-product FLOPs of one update, averaged over ``policy_delay`` updates (one with the actor's step)."""
    updates = agent.cfg.policy_delay
    with FlopCounterMode(display=False) as counter:
        for _ in range(updates):
            agent.update(sample)
    return counter.get_total_flops() / updates / 1e6


def _encoder_rows(agent_config: AgentConfig, warm_up: int, timed: int, rounds: int) -> list[dict[str, object]]:
    """The history encoders side by side at h = 41, batch 256, on the thread count already set."""
    obs_dim = STATE * ENCODER_HISTORY
    sample = _minibatch(ENCODER_BATCH, obs_dim)
    config = dataclasses.replace(agent_config, batch_size=ENCODER_BATCH)
    agents = {
        name: DDPG(obs_dim, ACTIONS, dataclasses.replace(config, history_encoder=name), history=ENCODER_HISTORY)
        for name in HISTORY_ENCODERS
    }
    for agent in agents.values():
        for _ in range(warm_up):
            agent.update(sample)
    times: dict[str, list[float]] = {name: [] for name in agents}
    for turn in range(rounds):
        names = list(agents)[turn % len(agents) :] + list(agents)[: turn % len(agents)]  # who goes first rotates
        for name in names:
            times[name].append(_timed_ms(agents[name], sample, timed))
    flops = {name: _mflop_per_update(agent, sample) for name, agent in agents.items()}
    rows: list[dict[str, object]] = []
    for name, agent in agents.items():
        first = agent.actor.net[0]
        rows.append(
            {
                "encoder": name,
                "actor's first layer reads": first.in_features,
                "ms/update (median)": statistics.median(times[name]),
                "ms/update (min)": min(times[name]),
                "x dense": statistics.median(t / d for t, d in zip(times[name], times["dense"])),
                "MFLOP/update": flops[name],
                "FLOP x dense": flops[name] / flops["dense"],
            }
        )
    return rows


def main(quick: bool = False) -> None:
    warm_up, timed = UPDATES(quick)
    agent_config = load_config(config_file("car_following"), algo="ddpg").agent
    before = torch.get_num_threads()
    rows = []
    try:
        torch.set_num_threads(1)
        encoders = _encoder_rows(agent_config, warm_up, max(1, timed // 3), ENCODER_ROUNDS(quick))
        for history in HISTORIES:
            for batch in BATCHES:
                row: dict[str, object] = {"h": history, "batch": batch}
                for threads in THREADS:
                    torch.set_num_threads(threads)
                    ms = _ms_per_update(agent_config, history, batch, warm_up, timed)
                    row[f"ms/update, {threads} thread(s)"] = ms
                rows.append(row)
    finally:
        torch.set_num_threads(before)
    write_report("ddpg_update", rows, quick=quick, warm_up=warm_up, timed=timed)
    write_report(
        "ddpg_update_encoders",
        encoders,
        quick=quick,
        history=ENCODER_HISTORY,
        state=STATE,
        batch=ENCODER_BATCH,
        threads=1,
        rounds=ENCODER_ROUNDS(quick),
        timed=max(1, timed // 3),
    )


if __name__ == "__main__":
    main(**vars(argument_parser(__doc__).parse_args()))
