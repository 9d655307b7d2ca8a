"""Bounded waits on another process: the tests that start a real command poll for a sign of progress
(a checkpoint, a claim, a log line) and must fail, not hang, when the command ends or stalls first."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable


def wait_while_running(
    ready: Callable[[], bool],
    what: str,
    process: subprocess.Popen,
    within_s: float,
    output: Callable[[], str] = lambda: "",
    poll_s: float = 0.1,
) -> None:
    """Poll ``ready()`` until it holds; fail if ``process`` ends first or ``within_s`` passes.

    :param what: the awaited sign, for the failure's message ("the first checkpoint").
    :param output: what the process has written so far, appended to a failure's message.
    """
    deadline = time.monotonic() + within_s
    while not ready():
        assert process.poll() is None, f"the process ended while waiting for {what}{output()}"
        assert time.monotonic() < deadline, f"still waiting for {what} after {within_s:g} s{output()}"
        time.sleep(poll_s)
