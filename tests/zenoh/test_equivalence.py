"""The same seeded episodes in-process and over three real processes are identical, step by step."""

from __future__ import annotations

import numpy as np
from conftest import remote_env

from pomsrl.carfollowing.env import CarFollowingEnv


def rollout(env: CarFollowingEnv, seed: int, steps: int) -> list[tuple]:
    observation, info = env.reset(seed=seed)
    rows = [(observation, 0.0, info["rho"], False, False)]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        action = np.array([rng.uniform(-1.0, 0.6), rng.uniform(-0.01, 0.01)], dtype=np.float32)
        observation, reward, terminated, truncated, info = env.step(action)
        rows.append((observation, reward, info["rho"], terminated, truncated, info["terminated_by"]))
        if terminated or truncated:
            break
    return rows


def test_in_process_and_distributed_episodes_are_identical(monitor, cosim):
    run, service = cosim
    # connected to both, as docs/protocol.md says: a peer found by gossip alone may never link
    # (tests/zenoh/test_faults.py, restart_monitor)
    remote, local = remote_env(run, monitor, service), CarFollowingEnv()
    try:
        for seed in (0, 11, 12345):
            distributed, reference = rollout(remote, seed, 300), rollout(local, seed, 300)
            assert len(distributed) == len(reference) > 1
            for k, (a, b) in enumerate(zip(distributed, reference)):
                assert np.array_equal(a[0], b[0]), f"seed {seed} step {k}: observations differ"
                assert a[1:] == b[1:], f"seed {seed} step {k}: reward/rho/flags {a[1:]} != {b[1:]}"
            assert remote.signals == local.signals
        assert remote.backend.stale == 0
    finally:
        remote.close()
        local.close()


def test_gymnasium_make_passes_the_zenoh_table_through(monitor, cosim):
    import gymnasium as gym

    from pomsrl import agents  # noqa: F401  (registers pomsrl/CarFollowing-v0)

    run, service = cosim
    env = gym.make("pomsrl/CarFollowing-v0", zenoh={"run": run, "connect": [monitor.endpoint, service.endpoint]})
    try:
        assert type(env.unwrapped.backend).__name__ == "RemoteBackend"
        _, info = env.reset(seed=1)
        _, _, _, _, step_info = env.step(np.zeros(2, dtype=np.float32))
        assert np.isfinite(info["rho"]) and np.isfinite(step_info["rho"])
    finally:
        env.close()
