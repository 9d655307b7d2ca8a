"""The run loop the cosim and monitor services share.

Zenoh delivers samples on its own threads; a service's callbacks only copy the bytes into a
bounded queue, and the main thread does the work (FMU steps, monitor updates). That keeps CPU
work off Zenoh's threads (one busy Python thread there pushed the p99 latency from 0.3 ms to
9-20 ms here) and lets SIGTERM/SIGINT stop the loop between two messages: the session is then
closed (its liveliness token disappears at once) and the process exits within a second.

When the queue is full, new samples are dropped and counted (DESIGN.md: no unbounded queue
between processes); in lockstep operation the queue holds at most one message per worker.
"""

from __future__ import annotations

import logging
import queue
import signal
import threading
import time
from collections.abc import Callable

from pomsrl.transport import protocol
from pomsrl.transport.errors import ProtocolError

logger = logging.getLogger(__name__)

POLL_S = 0.1
"""How often the loop checks for a stop request while idle."""


class ServiceLoop:
    """Queue, stop flag and signal handlers of one service process.

    :param session: an open Zenoh session (closed by :meth:`run` on exit).
    :param queue_size: bound of the inbox (samples beyond it are dropped and counted).
    """

    def __init__(self, session, *, queue_size: int = 1024) -> None:
        self.session = session
        self.inbox: queue.Queue[tuple[str, bytes]] = queue.Queue(queue_size)
        self.dropped = 0
        self._stop = threading.Event()
        self._subscribers: list = []

    def subscribe(self, key_expr: str) -> None:
        """Queue every sample on ``key_expr`` (the subscriber lives as long as the loop)."""
        def on_sample(sample) -> None:
            try:
                self.inbox.put_nowait((str(sample.key_expr), sample.payload.to_bytes()))
            except queue.Full:
                self.dropped += 1
                logger.warning("inbox full (%d): dropped a sample on %s", self.inbox.maxsize, sample.key_expr)

        self._subscribers.append(self.session.declare_subscriber(key_expr, on_sample))

    def publisher(self, key_expr: str):
        """A publisher tuned for lockstep messages: express (no batching), reliable, blocking."""
        import zenoh

        return self.session.declare_publisher(key_expr, express=True, congestion_control=zenoh.CongestionControl.BLOCK)

    def stop(self, *_: object) -> None:
        """Ask the loop to finish (safe from signal handlers and other threads)."""
        self._stop.set()

    def run(self, handle: Callable[[str, bytes], None], *, lifetime_s: float | None = None,
            ready: Callable[[], None] | None = None) -> None:
        """Handle queued samples until stopped, a signal arrives, or ``lifetime_s`` passes.

        ``handle(key, payload)`` may raise :class:`~pomsrl.transport.errors.ProtocolError`
        (logged by the caller's error path) but must not raise anything else for bad input.
        """
        previous = {}
        if threading.current_thread() is threading.main_thread():
            for number in (signal.SIGTERM, signal.SIGINT):
                previous[number] = signal.signal(number, self.stop)
        deadline = None if lifetime_s is None else time.monotonic() + lifetime_s
        try:
            if ready is not None:
                ready()
            while not self._stop.is_set():
                if deadline is not None and time.monotonic() > deadline:
                    logger.info("lifetime of %.1f s reached: stopping", lifetime_s)
                    break
                try:
                    key, payload = self.inbox.get(timeout=POLL_S)
                except queue.Empty:
                    continue
                handle(key, payload)
        finally:
            for number, handler in previous.items():
                signal.signal(number, handler)
            for subscriber in self._subscribers:
                subscriber.undeclare()
            self.session.close()


def error_reply(source: protocol.Source, payload: bytes, text: str) -> protocol.Error:
    """The ERROR that tells the sender of ``payload`` what was wrong, with its (episode, step) if readable."""
    try:
        _, episode, step = protocol.peek(payload)
    except ProtocolError:  # an unreadable header: the sender can only be told by key
        episode, step = 0, 0
    return protocol.Error(episode, step, source, text)
