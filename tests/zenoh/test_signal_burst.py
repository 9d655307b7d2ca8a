"""A burst of SIGTERMs stops a service once and cleanly.

A parent that dies sends PR_SET_PDEATHSIG once for every thread of its that ends (the child is
handed to a sibling thread each time), so a demo killed with kill -9 gives each service a burst
of SIGTERMs. Before: the loop's signal handler took a lock (``Event.set``); the next signal
interrupted it while holding it, and the monitor hung for good (1 run in 6 of
``test_demo_killed``), or the CLI's handler, restored mid-close, cut the close short. Here the
burst is sent directly, while an agent is stepping, so that handlers are busy.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time

import numpy as np
import pytest
from conftest import new_run, remote_env, start_cosim, start_monitor

BURST_S = 0.3
"""How long SIGTERMs are sent, as fast as one process can (thousands)."""
STOP_S = 15.0
"""Generous: a clean stop takes well under a second; a hang never ends."""


@pytest.mark.parametrize("target", ["monitor", "cosim"])
def test_a_burst_of_sigterms_stops_a_service_cleanly(target):
    run = new_run()
    monitor = start_monitor()
    cosim = start_cosim(run, (monitor.endpoint,))
    service = {"monitor": monitor, "cosim": cosim}[target]
    env = remote_env(run, monitor, cosim)
    try:
        env.reset(seed=0)
        for _ in range(20):
            env.step(np.zeros(2, dtype=np.float32))
        burst_end = time.monotonic() + BURST_S
        while time.monotonic() < burst_end and service.process.poll() is None:
            os.kill(service.process.pid, signal.SIGTERM)
        try:
            code = service.process.wait(STOP_S)
        except subprocess.TimeoutExpired:
            code = None
    finally:
        env.close()
        for other in (monitor, cosim):
            if other.process.poll() is None:
                other.process.kill()
                other.process.wait(10)
    log = service.log()
    assert code is not None, f"the {target} still ran {STOP_S:g} s after a burst of SIGTERMs:\n{log[-2000:]}"
    # 143 or -15: the burst outlasted the close and reached the CLI's own handler, which says so
    # and exits (then, in the interpreter's exit, the default action)
    assert code in (0, 128 + signal.SIGTERM, -signal.SIGTERM), f"the {target} exited with {code}:\n{log[-2000:]}"
    assert "Traceback" not in log, log[-2000:]
