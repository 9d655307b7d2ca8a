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
    kill_on_failure: bool = False,
) -> None:
    """Poll ``ready()`` until it holds; fail if ``process`` ends first or ``within_s`` passes.

    :param what: the awaited sign, for the failure's message ("the first checkpoint").
    :param output: what the process has written so far, appended to a failure's message (called
        after the kill with ``kill_on_failure``, so it may read the dead process's pipes).
    :param kill_on_failure: kill ``process`` (and reap it) before failing, for callers that
        have no other way to stop it.
    """
    deadline = time.monotonic() + within_s
    while not ready():
        if process.poll() is not None:
            problem = f"the process ended while waiting for {what}"
        elif time.monotonic() >= deadline:
            problem = f"still waiting for {what} after {within_s:g} s"
        else:
            time.sleep(poll_s)
            continue
        if kill_on_failure:
            process.kill()
            process.wait()
        raise AssertionError(problem + output())
