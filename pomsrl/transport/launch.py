"""Starting and stopping the service processes (demo, tests, benchmarks).

Services are started as fresh interpreters (``python -m pomsrl ...``), never forked: after a
``fork`` an inherited Zenoh session silently sends nothing and a new one can hang. Each child
gets a lifetime bound as well, and :func:`stop` sends SIGTERM, then SIGKILL after a grace
period, so no process outlives its caller by much even when the caller is killed.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import logging
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pomsrl.transport.errors import TransportError

logger = logging.getLogger(__name__)

_RUNNING: set[subprocess.Popen] = set()


_LIBC = ctypes.CDLL(None)
"""libc, loaded before any fork: a child between fork and exec may only make the prctl call."""


def die_with_parent(signal_number: int = signal.SIGKILL) -> None:
    """Get ``signal_number`` (SIGKILL) when the process that started this one dies (Linux;
    elsewhere nothing).

    For a child doing work its parent owns (a supervised command, a sweep's run, the cosim's FMU
    process, a demo's services): killing the parent, even with kill -9 or while an FMU hangs,
    must end it too, not leave it writing into a run folder. Safe as ``preexec_fn`` (one libc
    call, libc loaded here). The signal comes when the parent *thread* that started this process
    ends, so start such children from a thread that lives as long as they should; and it comes
    again for every other thread of the parent that ends after it (each one the child is handed
    to), so a child must take a burst of them as one request to stop.
    """
    with contextlib.suppress(AttributeError):  # no prctl outside Linux
        _LIBC.prctl(1, int(signal_number))  # PR_SET_PDEATHSIG


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago on ``host`` (the kernel's choice); an IPv6 address
    may be written with or without its brackets."""
    host = host.strip("[]")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        return probe.getsockname()[1]


_REMOVER = """
import shutil, sys
sys.stdin.buffer.read()  # returns at end of file: the parent closed the pipe or died
shutil.rmtree(sys.argv[1], ignore_errors=True)
"""


def remove_when_gone(path: Path) -> subprocess.Popen:
    """Start a watcher that removes the folder ``path`` when this process ends, however it ends.

    The watcher reads a pipe whose only writer is this process: kill -9 closes it as well as a
    normal exit, so a secret written there does not outlive its owner (``pomsrl demo``'s
    credentials). :func:`stop_cleaner` ends it at once.
    """
    return subprocess.Popen(
        [sys.executable, "-c", _REMOVER, str(path)],
        stdin=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        close_fds=True,
    )


def stop_cleaner(cleaner: subprocess.Popen, timeout_s: float = 5.0) -> None:
    """Close the pipe of a :func:`remove_when_gone` watcher: it removes its folder and exits."""
    if cleaner.stdin is not None:
        cleaner.stdin.close()
    try:
        cleaner.wait(timeout_s)
    except subprocess.TimeoutExpired:
        cleaner.kill()
        cleaner.wait()


@dataclass
class ServiceProcess:
    """A running ``pomsrl`` service and where it listens."""

    name: str
    process: subprocess.Popen
    endpoint: str
    log_path: str
    stop_seconds: float | None = field(default=None)

    def log(self) -> str:
        """What the process wrote to stderr so far."""
        with open(self.log_path, errors="replace") as log:
            return log.read()


def start(
    name: str,
    arguments: Sequence[str],
    endpoint: str,
    *,
    ready_timeout_s: float = 60.0,
    prefix: Sequence[str] = (),
    verbose: bool = True,
    with_parent: bool = False,
) -> ServiceProcess:
    """Start ``python -m pomsrl ARGUMENTS --listen ENDPOINT`` and wait for its ready line.

    :param with_parent: the service gets SIGTERM (it stops cleanly) when this process dies, even
        by kill -9 (:func:`die_with_parent`); call from the main thread then.
    """
    command = [*prefix, sys.executable, "-m", "pomsrl", *(["-v"] if verbose else []), *arguments, "--listen", endpoint]
    parent = os.getpid()

    def stop_with_parent() -> None:
        die_with_parent(signal.SIGTERM)
        if os.getppid() != parent:  # the parent died before the call above: nobody would signal
            os._exit(1)

    # the child writes the log; this process only needs the file's name (closed once the child has it)
    with tempfile.NamedTemporaryFile("w", prefix=f"pomsrl-{name}-", suffix=".log", delete=False) as log:
        process = subprocess.Popen(
            command,
            stdout=subprocess.PIPE,
            stderr=log,
            stdin=subprocess.DEVNULL,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            preexec_fn=stop_with_parent if with_parent else None,  # only prctl and getppid
        )
    _RUNNING.add(process)
    service = ServiceProcess(name, process, endpoint, log.name)
    stdout = process.stdout
    if stdout is None:  # cannot happen with stdout=PIPE; checked for the type checker
        raise TransportError(f"{name}: the child process has no stdout pipe")
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.append(stdout.readline()), daemon=True)
    reader.start()
    reader.join(ready_timeout_s)
    if not lines or "ready" not in lines[0]:
        stop(service)
        raise TransportError(
            f"{name} ({' '.join(command)}) did not become ready within {ready_timeout_s:g} s; "
            f"its log:\n{service.log()[-3000:]}"
        )
    return service


def stop(service: ServiceProcess, grace_s: float = 2.0, signal_number: int = signal.SIGTERM) -> int:
    """Send ``signal_number`` (SIGTERM), wait up to ``grace_s``, then SIGKILL.

    Records :attr:`ServiceProcess.stop_seconds` when the process exited within the grace period.
    """
    process = service.process
    started = time.monotonic()
    if process.poll() is None:
        process.send_signal(signal_number)
        try:
            process.wait(grace_s)
            service.stop_seconds = time.monotonic() - started
        except subprocess.TimeoutExpired:
            logger.warning(
                "%s did not stop within %.1f s of signal %d: killing it", service.name, grace_s, signal_number
            )
            process.kill()
            process.wait()
    _RUNNING.discard(process)
    if process.stdout is not None:
        process.stdout.close()
    return process.returncode


@atexit.register
def _kill_leftovers() -> None:
    for process in list(_RUNNING):
        if process.poll() is None:
            process.kill()
