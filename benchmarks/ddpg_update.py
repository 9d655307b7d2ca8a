"""Cost of one DDPG update with the shipped car-following agent, by batch size, input and threads.

Training time is mostly updates (about three quarters of a 300k-step ddpg run), so this is
the number a faster schedule has to beat. One update = the critics' step and, every
``policy_delay`` updates, the actor's step and the target update, on a fixed random minibatch.
Inputs: one state (h = 1, ddpg) and the h = 41 history of pom-sddpg. Threads: torch's
intra-op threads (runs use one, so that two runs share the two cores).
Run: ``python -m benchmarks.ddpg_update``.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch

from benchmarks.report import write_report
from pomsrl.agents.config import AgentConfig, load_config
from pomsrl.agents.ddpg import DDPG
from pomsrl.agents.replay import ReplaySample
from pomsrl.carfollowing.defaults import config_file

STATE, ACTIONS = 8, 2
HISTORIES = (1, 41)
BATCHES = (128, 256, 512)
THREADS = (1, 2)
WARM_UP, TIMED = 100, 600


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


def _ms_per_update(agent_config: AgentConfig, history: int, batch: int) -> float:
    agent = DDPG(STATE * history, ACTIONS, dataclasses.replace(agent_config, batch_size=batch))
    sample = _minibatch(batch, STATE * history)
    for _ in range(WARM_UP):
        agent.update(sample)
    started = time.perf_counter()
    for _ in range(TIMED):
        agent.update(sample)
    return (time.perf_counter() - started) / TIMED * 1e3


def main() -> None:
    agent_config = load_config(config_file("car_following"), algo="ddpg").agent
    before = torch.get_num_threads()
    rows = []
    try:
        for history in HISTORIES:
            for batch in BATCHES:
                row: dict[str, object] = {"h": history, "batch": batch}
                for threads in THREADS:
                    torch.set_num_threads(threads)
                    row[f"ms/update, {threads} thread(s)"] = _ms_per_update(agent_config, history, batch)
                rows.append(row)
    finally:
        torch.set_num_threads(before)
    write_report("ddpg_update", rows, warm_up=WARM_UP, timed=TIMED)


if __name__ == "__main__":
    main()
