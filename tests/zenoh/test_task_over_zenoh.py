"""A task over Zenoh: `pomsrl monitor serve --task` and `pomsrl cosim serve` give the episode of the
in-process environment, float for float (the cart-pole task, a spec that is not car following's)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import LIFETIME, loopback, new_run

from pomsrl.tasks.env import TaskEnv
from pomsrl.transport import launch


@pytest.fixture(scope="module")
def services():
    run = new_run()
    monitor = launch.start("monitor", ["monitor", "serve", "--task", "cartpole", "--lifetime", LIFETIME], loopback())
    cosim = launch.start(
        "cosim",
        ["cosim", "serve", "cartpole", "--run", run, "--connect", monitor.endpoint, "--lifetime", LIFETIME],
        loopback(),
    )
    yield run, monitor, cosim
    launch.stop(cosim)
    launch.stop(monitor)


def _episode(env: TaskEnv, seed: int) -> list[tuple]:
    forces = np.random.default_rng(seed).uniform(-1.0, 1.0, 500).astype(np.float32)
    _, info = env.reset(seed=seed)
    rows = [(tuple(info["signals"].values()), info["rho"], 0.0, False)]
    for force in forces:
        _, reward, terminated, truncated, info = env.step(np.array([force]))
        rows.append((tuple(info["signals"].values()), info["rho"], reward, terminated))
        if terminated or truncated:
            break
    return rows


def test_an_episode_over_zenoh_equals_the_one_in_process(services):
    run, monitor, cosim = services
    remote = TaskEnv("cartpole", zenoh={"run": run, "connect": [monitor.endpoint, cosim.endpoint]})
    local = TaskEnv("cartpole")
    try:
        for seed in (0, 1):
            over_zenoh, in_process = _episode(remote, seed), _episode(local, seed)
            assert len(over_zenoh) > 5
            assert over_zenoh == in_process
    finally:
        remote.close()
        local.close()


def test_a_monitor_of_another_spec_is_refused_naming_the_difference(services):
    run = new_run()
    other = launch.start("monitor", ["monitor", "serve", "--lifetime", LIFETIME], loopback())  # car following's
    cosim = launch.start(
        "cosim", ["cosim", "serve", "cartpole", "--run", run, "--connect", other.endpoint, "--lifetime", LIFETIME],
        loopback(),
    )  # fmt: skip
    try:
        with pytest.raises(Exception, match="spec is") as refused:
            TaskEnv("cartpole", zenoh={"run": run, "connect": [other.endpoint, cosim.endpoint]}).reset(seed=0)
        assert "theta" in str(refused.value)
    finally:
        launch.stop(cosim)
        launch.stop(other)
