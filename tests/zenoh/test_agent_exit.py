"""An agent process always ends: without env.close(), and after CosimUnavailable.

Before, a script that stepped the environment over Zenoh and did not close it hung forever at
exit (the session's callback threads are non-daemon threads the interpreter joins before any
atexit handler), and so did one that left through an uncaught CosimUnavailable.
"""

from __future__ import annotations

import subprocess
import sys
import time

from conftest import new_run, start_cosim

from pomsrl.transport import launch

SCRIPT = """
import sys, numpy as np
from pomsrl.carfollowing.env import CarFollowingEnv
env = CarFollowingEnv(zenoh={{"run": "{run}", "connect": {connect!r}}})
env.reset(seed=0)
env.step(np.zeros(2, dtype=np.float32))
print("stepped", flush=True)
if {wait_for_kill}:
    sys.stdin.readline()  # the test kills the cosim now
    while True:
        env.step(np.zeros(2, dtype=np.float32))
"""


def _agent(run: str, services, wait_for_kill: bool) -> subprocess.Popen:
    code = SCRIPT.format(run=run, connect=[s.endpoint for s in services], wait_for_kill=wait_for_kill)
    return subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def test_a_script_that_forgets_to_close_the_env_exits(monitor, cosim):
    run, service = cosim
    agent = _agent(run, (monitor, service), wait_for_kill=False)
    started = time.monotonic()
    out, err = agent.communicate(timeout=30)
    assert agent.returncode == 0, err[-2000:]
    assert out.strip() == "stepped"
    assert time.monotonic() - started < 25


def test_the_agent_process_exits_after_cosim_unavailable(monitor):
    run = new_run()
    service = start_cosim(run, (monitor.endpoint,))
    agent = _agent(run, (monitor, service), wait_for_kill=True)
    try:
        assert agent.stdout is not None and agent.stdout.readline().strip() == "stepped"
        launch.stop(service, signal_number=9)
        killed = time.monotonic()
        agent.stdin.write("\n")
        agent.stdin.flush()
        _, err = agent.communicate(timeout=20)
        ended_s = time.monotonic() - killed
    finally:
        if agent.poll() is None:
            agent.kill()
        launch.stop(service)
    assert agent.returncode == 1
    assert "CosimUnavailable" in err, err[-2000:]
    assert ended_s < 10, f"the agent took {ended_s:.1f} s to end"
