"""Monitor and agent on different hosts: two network namespaces joined by a veth pair.

The monitor runs in namespace A (its own address, its own loopback); the cosim and the agent
run in namespace B; the only way between them is the veth link, so the episode crosses it for
real. Needs root and ``ip netns`` (CI runs as root); skipped with the reason otherwise.
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import textwrap
from collections.abc import Iterator

import pytest
from conftest import start_cosim, start_monitor

from pomsrl.carfollowing.env import CarFollowingEnv
from pomsrl.transport import launch

EPISODE = textwrap.dedent("""
    import json, sys
    import numpy as np
    from pomsrl.carfollowing.env import CarFollowingEnv
    env = CarFollowingEnv(zenoh={"run": "hosts", "connect": sys.argv[1:]})
    observation, info = env.reset(seed=21)
    rhos = [info["rho"]]
    for _ in range(300):
        _, _, terminated, truncated, info = env.step(np.array([0.0, 0.0], dtype=np.float32))
        rhos.append(info["rho"])
        if terminated or truncated:
            break
    env.close()
    print(json.dumps(rhos))
""")


def _ip(*arguments: str) -> None:
    subprocess.run(["ip", *arguments], check=True, capture_output=True, text=True, timeout=10)


@pytest.fixture
def hosts() -> Iterator[tuple[str, str, str, str]]:
    """Two namespaces (names, addresses) joined by a veth pair; removed afterwards."""
    tag = f"{os.getpid() % 10000}{random.randrange(100)}"
    a, b = f"pomsrlA{tag}", f"pomsrlB{tag}"
    subnet = f"10.{random.randrange(100, 250)}.{random.randrange(1, 250)}"
    try:
        _ip("netns", "add", a)
    except (OSError, subprocess.CalledProcessError) as error:
        pytest.skip(f"network namespaces unavailable (needs root and iproute2): {getattr(error, 'stderr', error)}")
    try:
        _ip("netns", "add", b)
        _ip("link", "add", f"va{tag}", "type", "veth", "peer", "name", f"vb{tag}")
        for namespace, device, address in ((a, f"va{tag}", f"{subnet}.1"), (b, f"vb{tag}", f"{subnet}.2")):
            _ip("link", "set", device, "netns", namespace)
            _ip("-n", namespace, "addr", "add", f"{address}/24", "dev", device)
            _ip("-n", namespace, "link", "set", device, "up")
            _ip("-n", namespace, "link", "set", "lo", "up")
        yield a, b, f"{subnet}.1", f"{subnet}.2"
    finally:
        for namespace in (a, b):
            subprocess.run(["ip", "netns", "del", namespace], capture_output=True, timeout=10)


def test_one_episode_across_two_hosts(hosts):
    a, b, address_a, address_b = hosts
    monitor = start_monitor(endpoint=f"tcp/{address_a}:7447", prefix=("ip", "netns", "exec", a))
    cosim = None
    try:
        cosim = start_cosim(
            "hosts", (monitor.endpoint,), endpoint=f"tcp/{address_b}:7447", prefix=("ip", "netns", "exec", b)
        )
        agent = subprocess.run(
            ["ip", "netns", "exec", b, sys.executable, "-c", EPISODE, monitor.endpoint, cosim.endpoint],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert agent.returncode == 0, agent.stderr[-3000:]
        distributed = json.loads(agent.stdout.strip().splitlines()[-1])
    finally:
        if cosim is not None:
            launch.stop(cosim)
        launch.stop(monitor)
    local = CarFollowingEnv()
    _, info = local.reset(seed=21)
    reference = [info["rho"]]
    for _ in range(len(distributed) - 1):
        reference.append(local.step([0.0, 0.0])[4]["rho"])
    local.close()
    assert len(distributed) > 100 and distributed == reference
