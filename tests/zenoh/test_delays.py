"""Randomly delayed replies and forged stale ones never pair a robustness value with the wrong step."""

from __future__ import annotations

import numpy as np
from conftest import new_run, remote_env, start_cosim, start_monitor

from pomsrl.carfollowing.env import CarFollowingEnv
from pomsrl.transport import launch

STEPS = 10_000


def test_ten_thousand_delayed_steps_have_zero_mispaired_robustness_values():
    # each reply waits U(0, 0.5 ms); 30 % of the steps first get a forged reply for the
    # previous step whose value is off by one, often arriving before the real reply
    monitor = start_monitor("--inject-delay", "0.0005", "--inject-stale", "0.3")
    run = new_run()
    cosim = start_cosim(run, (monitor.endpoint,))
    remote, local = remote_env(run, monitor, cosim), CarFollowingEnv()
    rng = np.random.default_rng(0)
    distributed, reference = [], []
    try:
        seed = 0
        while len(distributed) < STEPS:
            seed += 1
            for env, rows in ((remote, distributed), (local, reference)):
                rows.append(env.reset(seed=seed)[1]["rho"])
            while len(distributed) < STEPS:
                action = np.array([rng.uniform(-1.0, 0.7), rng.uniform(-0.01, 0.01)], dtype=np.float32)
                ended = False
                for env, rows in ((remote, distributed), (local, reference)):
                    _, _, terminated, truncated, info = env.step(action)
                    rows.append(info["rho"])
                    ended = terminated or truncated
                if ended:
                    break
        stale = remote.backend.stale
    finally:
        remote.close()
        local.close()
        launch.stop(cosim)
        launch.stop(monitor)
    mispaired = [k for k, (a, b) in enumerate(zip(distributed, reference)) if a != b]
    assert len(distributed) == len(reference) >= STEPS
    assert mispaired == []
    assert stale > 0.2 * STEPS  # the forged replies really arrived and were dropped
