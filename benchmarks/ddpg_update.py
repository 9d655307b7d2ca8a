"""Cost of one DDPG update with the shipped car-following agent, by batch size, input and threads.

Training time is mostly updates (about three quarters of a 300k-step ddpg run), so this is
the number a faster schedule has to beat. One update = the critics' step and, every
``policy_delay`` updates, the actor's step and the target update, on a fixed random minibatch.
Inputs: one state (h = 1, ddpg) and the h = 41 history of pom-sddpg. Threads: torch's
intra-op threads (runs use one, so that two runs share the two cores).
Run: ``python -m benchmarks.ddpg_update [--quick]``.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch

from benchmarks.report import Size, argument_parser, write_report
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
    started = time.perf_counter()
    for _ in range(timed):
        agent.update(sample)
    return (time.perf_counter() - started) / timed * 1e3


def main(quick: bool = False) -> None:
    warm_up, timed = UPDATES(quick)
    agent_config = load_config(config_file("car_following"), algo="ddpg").agent
    before = torch.get_num_threads()
    rows = []
    try:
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


if __name__ == "__main__":
    main(**vars(argument_parser(__doc__).parse_args()))
