"""Standard streams whose reader has gone: ``pomsrl simulate | head`` must end quietly.

Python ignores SIGPIPE, so a write to a pipe nobody reads raises ``BrokenPipeError`` where a C
tool would just die from the signal; uncaught, that is a traceback (and, in the supervisor's
relay thread, ``Exception in thread pomsrl-relay``). The convention this module implements is
the shell's: stop writing, say nothing, exit with 128 + SIGPIPE. What is still buffered for the
stream would fail again when the interpreter flushes it at exit, so the stream's file
descriptor is pointed at /dev/null first. Commands whose files are their result (``evaluate``,
``derive``, ``spec eval``) print through :class:`Report` instead, which stops the output but
not the work.
"""

from __future__ import annotations

import os
import select
import signal
from typing import IO

BROKEN_PIPE_STATUS = 128 + signal.SIGPIPE
"""The exit status of a command whose output was cut off by its reader (a shell's 141)."""


def reader_gone(stream: IO[str]) -> bool:
    """Whether ``stream`` is a pipe whose every reader has closed it (the kernel says POLLERR)."""
    try:
        descriptor = stream.fileno()
    except (OSError, ValueError):  # closed, or not backed by a file descriptor (a test's StringIO)
        return False
    poller = select.poll()
    poller.register(descriptor, select.POLLOUT)
    return any(events & select.POLLERR for _, events in poller.poll(0))


def discard_if_gone(stream: IO[str]) -> bool:
    """If ``stream``'s reader has gone, :func:`discard` what it still writes; whether it had.

    After a ``BrokenPipeError`` this tells the closed standard stream from some other pipe,
    whose error is real and must not be swallowed."""
    if not reader_gone(stream):
        return False
    discard(stream)
    return True


def discard(stream: IO[str]) -> None:
    """Send whatever ``stream`` still writes, buffered or not, to /dev/null."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, stream.fileno())
    finally:
        os.close(devnull)


class Report:
    """Lines a command prints about work whose files matter more than its output (evaluate, derive, spec eval).

    ``pomsrl evaluate ... | head -1`` used to lose evaluation.json: the command prints each
    policy's summary as it is scored, the second line met a closed pipe, and the command died
    before writing its file. A report whose reader has gone stops printing and lets the command
    finish its files; :meth:`status` then says output was cut off (128 + SIGPIPE), as the
    supervisor says of a ``train`` that finished while its reader was gone.
    """

    def __init__(self, stream: IO[str]) -> None:
        self.stream = stream
        self.cut_off = False

    def __call__(self, line: str) -> None:
        """Print ``line`` (flushed, so a reader sees it while the work goes on), unless the reader has gone."""
        if self.cut_off:
            return
        try:
            print(line, file=self.stream, flush=True)
        except BrokenPipeError:
            if not discard_if_gone(self.stream):  # some other pipe: a real error
                raise
            self.cut_off = True

    def status(self, code: int) -> int:
        """The command's exit status: ``code``, or 128 + SIGPIPE if it succeeded but not all was shown."""
        return BROKEN_PIPE_STATUS if code == 0 and self.cut_off else code
