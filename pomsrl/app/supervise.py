"""``pomsrl simulate`` and ``pomsrl train`` under a supervisor: FMU watchdog and crash reports.

Why a second process: an FMU that never returns from a call cannot be interrupted from Python
(the call is native code), and one that segfaults takes its process, and what Python would
have said, with it. Before, both ended a run silently (exit 139, an empty log, no trajectory)
or never ended it. So the command re-runs itself as a child (the same arguments, a fresh
interpreter) while this process watches the child's FMU calls through
:mod:`pomsrl.cosim.watch`:

- a call that has not returned after ``--step-timeout`` seconds: the child is killed and the
  error names instance, FMU, step and time (exit status 1);
- the child dies from a signal (a segfault in an FMU): the error names the signal, instance,
  FMU, step and time (exit status 128 + the signal); a signal another process sent it
  (``kill -9``, the out-of-memory killer) is reported as such;
- SIGTERM/SIGINT to this process are passed to the child (killed after a grace period when an
  FMU keeps it from stopping), which stops cleanly and says so itself.

The child's ``TMPDIR`` is a folder of this process's, removed at the end: what the child
extracted there (fmpy unpacks every FMU into a temporary folder) goes with it, even when the
child was killed before it could clean up. Output the child writes is relayed line by line; a
reader of this process's output that leaves early (``pomsrl simulate | head``) ends the relay
quietly, and the child's next write fails as it would in a shell pipeline.

What was recorded stays: ``simulate`` records its trajectory into a memory-mapped file as it
goes, which outlives the child, and the supervisor writes it out with the error (see
:func:`pomsrl.cosim.recording.recover`); ``train`` keeps its checkpoints and metrics. The
watchdog counts only time inside FMU calls, so learning updates between steps never trip it.
``--step-timeout 0`` runs in this process, without a supervisor, as before.
"""

from __future__ import annotations

import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import FrameType
from typing import IO

from pomsrl.app import streams
from pomsrl.cosim import watch
from pomsrl.transport.launch import die_with_parent

logger = logging.getLogger(__name__)

POLL_S = 0.05
"""How often the supervisor looks at the child (the watchdog's resolution)."""
GRACE_S = 5.0
"""How long a child gets to stop after SIGTERM/SIGINT before it is killed."""
DEFAULT_STEP_TIMEOUT_S = 60.0


def is_child() -> bool:
    """True in the supervised child (it runs the command itself)."""
    return bool(os.environ.get(watch.ENV))


def run(
    command: str,
    argv: Sequence[str],
    step_timeout_s: float,
    on_failure: Callable[[str], None],
    next_step: str = "",
) -> int:
    """Run ``python -m pomsrl ARGV`` as a watched child; returns the exit status for the command.

    :param on_failure: called with the error text when the child hung or died from a signal,
        before the error is printed (simulate writes the trajectory so far there).
    :param next_step: what the user can do then, appended to the error (train: how to resume).
    """
    folder = Path(tempfile.mkdtemp(prefix="pomsrl-watch-"))
    watched = watch.WatchFile(folder / "progress")
    scratch = folder / "tmp"
    scratch.mkdir()
    child = subprocess.Popen(
        [sys.executable, "-m", "pomsrl", *argv],
        env={**os.environ, watch.ENV: str(watched.path), "PYTHONUNBUFFERED": "1", "TMPDIR": str(scratch)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        errors="replace",
        preexec_fn=die_with_parent,  # only prctl; this process has no other threads yet
    )
    # relayed line by line through this process's streams (so a caller that captures them sees the child's)
    cut_off = threading.Event()
    relays = [_relay(child.stdout, lambda: sys.stdout, cut_off), _relay(child.stderr, lambda: sys.stderr, cut_off)]
    stop_requested: list[float] = []

    def forward(number: int, _frame: FrameType | None) -> None:
        if stop_requested:  # passed on once: the rest of a burst is the same request
            return
        stop_requested.append(time.monotonic())
        if child.poll() is None:
            child.send_signal(number)

    previous = {number: signal.signal(number, forward) for number in (signal.SIGTERM, signal.SIGINT)}
    try:
        error = _watch(child, watched, step_timeout_s, stop_requested)
        code = child.returncode
        if error is None and code < 0 and not stop_requested:  # a signal this process did not pass on
            error = _died(command, signal.Signals(-code), watched)
            code = 128 - code
        elif error is not None:
            code = 1
    finally:
        if not stop_requested:  # after a signal, the rest of a burst must not cut this cleanup short
            for number, handler in previous.items():
                signal.signal(number, handler)
        for relay in relays:
            relay.join(timeout=5.0)
        watched.close()
        shutil.rmtree(folder, ignore_errors=True)
    if error is not None:
        on_failure(error)
        print(f"pomsrl {command}: error: {error}{f'; {next_step}' if next_step else ''}", file=sys.stderr)
    if code == 0 and cut_off.is_set():  # all done, but not all of it could be shown
        return streams.BROKEN_PIPE_STATUS
    return code if code >= 0 else 128 - code


CRASH_SIGNALS = frozenset({signal.SIGSEGV, signal.SIGBUS, signal.SIGILL, signal.SIGFPE, signal.SIGABRT})
"""Signals a process gets from its own code (an FMU crashing in native code), not from another process."""


def _died(command: str, number: signal.Signals, watched: watch.WatchFile) -> str:
    """What the child's death from ``number`` means, in words."""
    if number not in CRASH_SIGNALS:
        who = ": kill -9 or the kernel's out-of-memory killer" if number == signal.SIGKILL else ""
        return f"the {command} process died from {number.name} (sent by another process{who})"
    where = watched.where()
    place = where.describe() if where is not None else "outside any FMU call"
    return (
        f"the {command} process died from {number.name} in {place}: an FMU crashed in native code "
        "(its Python stack is in the log above)"
    )


def _relay(stream: IO[str] | None, target: Callable[[], IO[str]], cut_off: threading.Event) -> threading.Thread:
    """Copy the child's ``stream`` to ``target`` line by line until it ends or nobody reads ``target``.

    When the reader is gone, the child's end is closed too: its next write fails and it stops
    quietly (pomsrl.app.cli), as the writer of a shell pipeline would; ``cut_off`` is set.
    """

    def copy() -> None:
        if stream is None:
            return
        try:
            for line in stream:
                out = target()
                out.write(line)
                out.flush()
        except BrokenPipeError:
            streams.discard(target())
            cut_off.set()
        finally:
            stream.close()

    thread = threading.Thread(target=copy, name="pomsrl-relay", daemon=True)
    thread.start()
    return thread


def _watch(
    child: subprocess.Popen, watched: watch.WatchFile, step_timeout_s: float, stop_requested: list[float]
) -> str | None:
    """Wait for the child; kill it when an FMU call outlasts the limit (returns the error)."""
    last, since = watched.state(), time.monotonic()
    while child.poll() is None:
        time.sleep(POLL_S)
        now = time.monotonic()
        if stop_requested and now - stop_requested[0] > GRACE_S:
            logger.warning("the child did not stop within %.0f s of the signal: killing it", GRACE_S)
            child.kill()
        state = watched.state()
        if state != last or state[0] < 0:
            last, since = state, now
            continue
        if now - since > step_timeout_s:
            where = watched.where(state[0])
            child.kill()
            child.wait()
            place = where.describe() if where is not None else f"FMU slot {state[0]}"
            return (
                f"{place} did not return from its FMI call within the step limit of {step_timeout_s:g} s "
                "(wall clock): the FMU hangs; the run was stopped (raise the limit with --step-timeout)"
            )
    return None
