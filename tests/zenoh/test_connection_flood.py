"""Idle unauthenticated TCP connections do not keep authenticated processes apart.

Before: 400 idle TCP connections to the cosim's port, without a byte of Zenoh, filled Zenoh's
queue of links being opened (``accept_pending`` 100, each waiting ``accept_timeout`` 10 s for
its handshake): a new agent got ``no cosim process serves run r1 worker 0 ... after 20 s``, and
a running agent died with ``MonitorUnavailable ... no reply within 2 s``. Now the shipped
configs bound the wait for a handshake and admit more pending links (pomsrl.transport.session,
LINK_LIMITS). The test floods the cosim's and the monitor's ports while one agent runs and a
new one starts, and prints what they survived (``pytest -s``).
"""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from conftest import new_run, remote_env, start_cosim

from pomsrl.transport import launch

FLOOD = int(__import__("os").environ.get("POMSRL_FLOOD", "200"))
"""Idle connections per flooded port (the issue's probe had 400 on one port)."""
HOLD_S = 6.0
"""How long the flood holds its connections (re-opening each one the service closes)."""


def _flood(endpoint: str, count: int, stop: threading.Event, opened: list[int]) -> None:
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    sockets: list[socket.socket] = []
    deadline = time.monotonic() + HOLD_S
    try:
        while not stop.is_set() and time.monotonic() < deadline:
            alive = []
            for sock in sockets:  # keep the ones the service still holds, re-open the others
                try:
                    sock.setblocking(False)
                    closed = sock.recv(1, socket.MSG_PEEK) == b""
                except BlockingIOError:
                    closed = False
                except OSError:
                    closed = True
                if closed:
                    sock.close()
                else:
                    alive.append(sock)
            sockets = alive
            while len(sockets) < count:
                try:
                    sockets.append(socket.create_connection((host, int(port)), timeout=1.0))
                    opened[0] += 1
                except OSError:
                    break
            stop.wait(0.2)
    finally:
        for sock in sockets:
            sock.close()


def _newcomer(monitor: launch.ServiceProcess, result: dict) -> None:
    """A cosim and an agent started during the flood: seconds until the agent is connected."""
    began = time.monotonic()
    run = new_run()
    cosim = start_cosim(run, (monitor.endpoint,))
    try:
        env = remote_env(run, monitor, cosim, connect_timeout_s=20.0)
        result["connected_s"] = time.monotonic() - began
        try:
            env.reset(seed=2)
            env.step(np.zeros(2, dtype=np.float32))
            result["stepped"] = True
        finally:
            env.close()
    except Exception as error:  # noqa: BLE001 (reported by the test, whatever it is)
        result["error"] = f"{type(error).__name__}: {error}"
    finally:
        launch.stop(cosim)


@pytest.mark.parametrize("flood", [FLOOD])
def test_a_running_and_a_new_agent_survive_idle_connections(monitor, flood):
    run = new_run()
    cosim = start_cosim(run, (monitor.endpoint,))
    running = remote_env(run, monitor, cosim)
    stop = threading.Event()
    opened = [0]
    floods = [
        threading.Thread(target=_flood, args=(service.endpoint, flood, stop, opened), daemon=True)
        for service in (cosim, monitor)
    ]
    newcomer: dict = {}
    late = threading.Thread(target=_newcomer, args=(monitor, newcomer), daemon=True)
    steps, slowest = 0, 0.0
    try:
        running.reset(seed=1)
        for thread in floods:
            thread.start()
        time.sleep(1.0)  # the flood is in place
        late.start()
        began = time.monotonic()
        while time.monotonic() - began < HOLD_S - 1.5:
            asked = time.monotonic()
            _, _, terminated, truncated, _ = running.step(np.zeros(2, dtype=np.float32))
            slowest = max(slowest, time.monotonic() - asked)
            steps += 1
            if terminated or truncated:
                running.reset(seed=3)
            time.sleep(0.01)
        late.join(30)
    finally:
        stop.set()
        for thread in floods:
            thread.join(HOLD_S + 2)
        running.close()
        launch.stop(cosim)
    print(
        f"flood of {flood} idle connections on each of 2 ports ({opened[0]} opened in all): the running agent "
        f"stepped {steps} times, slowest step {slowest * 1000:.0f} ms; a new cosim + agent connected in "
        f"{newcomer.get('connected_s', float('nan')):.2f} s"
    )
    assert "error" not in newcomer, newcomer.get("error")
    assert newcomer.get("stepped") and newcomer["connected_s"] < 15
