"""``kill -9`` of ``pomsrl demo`` takes its services and its secrets with it.

Before: the monitor and the cosim of a killed demo served on until their lifetime (120 s), and
the demo's private credentials folder stayed in the temporary folder for good. Now the services
get SIGTERM when the demo dies (PR_SET_PDEATHSIG), stop cleanly and remove the folder; the demo
itself removes it as soon as every session has read it. Killed while starting (the monitor is
up, the cosim starting) and while running episodes.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

GONE_S = 10.0
"""How long the services get to go (the cosim supervisor lets its child stop for up to 2 s)."""


def _children(pid: int) -> set[int]:
    """Every live descendant of ``pid``."""
    found: set[int] = set()
    todo = [pid]
    while todo:
        parent = todo.pop()
        for task in Path(f"/proc/{parent}/task").glob("*"):
            try:
                kids = {int(k) for k in (task / "children").read_text().split()}
            except OSError:
                continue
            todo += kids - found
            found |= kids
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.parametrize("when", ["starting", "running"])
def test_kill_9_of_the_demo_ends_its_services_and_removes_its_credentials(tmp_path, when):
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    out = tmp_path / "demo"
    command = [sys.executable, "-m", "pomsrl", "demo", "--out", str(out), "--episodes", "100", "--policy", "random"]
    demo = subprocess.Popen(
        command, env={**os.environ, "TMPDIR": str(scratch)}, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    services: set[int] = set()
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and demo.poll() is None:
            services |= _children(demo.pid)
            up = any(b"monitor" in Path(f"/proc/{p}/cmdline").read_bytes() for p in services if _alive(p))
            if (when == "starting" and up and list(scratch.glob("pomsrl-demo-*"))) or (
                when == "running" and (out / "config.toml").exists()
            ):
                break
            time.sleep(0.05)
        assert demo.poll() is None, demo.stderr.read().decode()[-2000:] if demo.stderr else ""
        services |= _children(demo.pid)
        assert services, "the demo started no service"
        os.kill(demo.pid, signal.SIGKILL)
        demo.wait(10)
        killed = time.monotonic()
        while any(_alive(p) for p in services) and time.monotonic() - killed < GONE_S:
            time.sleep(0.05)
        gone_s = time.monotonic() - killed
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait(10)
        left = [p for p in services if _alive(p)]
        for pid in left:  # never leave them behind, whatever the test found
            os.kill(pid, signal.SIGKILL)
    print(f"killed while {when}: {len(services)} service processes gone {gone_s:.2f} s after kill -9 of the demo")
    assert not left, f"service processes {left} outlived the demo"
    assert not list(scratch.glob("pomsrl-demo-*")), "the demo's private credentials folder outlived it"
