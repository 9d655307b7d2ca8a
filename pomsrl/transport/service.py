"""The run loop the cosim and monitor services share.

Zenoh delivers samples on its own threads. A service handles each sample right there, under
one lock (so handlers never run concurrently): the work per message is short (an FMU step,
a monitor update: tens of microseconds), and a hand-off to the main thread through a queue
cost about 100 us per hop on this machine (measured in benchmarks/zenoh_step.py before this
design). No learning or other long CPU work ever runs in a service process, so nothing competes
with Zenoh's threads for the GIL (one busy Python thread pushed Zenoh's p99 from 0.3 ms to
9-20 ms here). The main thread only waits for SIGTERM/SIGINT or the lifetime; it then closes
the session (its liveliness token disappears at once) and the process exits within a second.

Zenoh's own transmission queues are bounded; with BLOCK congestion control a publisher waits
(bounded by Zenoh's timeout) rather than drop a lockstep message (DESIGN.md: bounded channels).
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from pomsrl.transport import protocol
from pomsrl.transport.errors import ProtocolError
from pomsrl.transport.session import describe, open_config, pin_listen_ports

if TYPE_CHECKING:
    import zenoh

logger = logging.getLogger(__name__)

POLL_S = 0.1
"""How often the loop checks for a stop request while idle."""
STUCK_S = 1.0
"""How long a stopping service waits for the message being handled."""
STUCK_EXIT = 3
"""Exit status of a service that stopped while a handler was stuck."""


class ServiceLoop:
    """Subscriptions, stop flag and signal handlers of one service process.

    :param config: the service's Zenoh config (:func:`~pomsrl.transport.session.build_config`);
        the loop opens its session, able to say where it listens, and :meth:`run` closes it.
    :param handle: ``handle(key, payload)`` for every sample; it must catch what bad input raises.
    """

    def __init__(self, config: zenoh.Config, handle: Callable[[str, bytes], None]) -> None:
        pin_listen_ports(config)
        self._config = config
        self.session = open_config(config)
        self._handle = handle
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._signalled = False
        self._declared: list[zenoh.Subscriber[None] | zenoh.Queryable[None]] = []

    def subscribe(self, key_expr: str) -> None:
        """Handle every sample on ``key_expr`` (the subscriber lives as long as the loop)."""

        def on_sample(sample: zenoh.Sample) -> None:
            with self._lock:
                if not self._stop.is_set():
                    self._handle(str(sample.key_expr), sample.payload.to_bytes())

        self._declared.append(self.session.declare_subscriber(key_expr, on_sample))

    def answer(self, key_expr: str, reply: Callable[[zenoh.Query], None]) -> None:
        """Answer queries on ``key_expr`` with ``reply`` (the queryable lives as long as the loop,
        and is undeclared with the subscriptions when it stops)."""
        self._declared.append(self.session.declare_queryable(key_expr, reply))

    def publisher(self, key_expr: str) -> zenoh.Publisher:
        """A publisher tuned for lockstep messages: express (no batching), reliable, blocking."""
        import zenoh

        return self.session.declare_publisher(key_expr, express=True, congestion_control=zenoh.CongestionControl.BLOCK)

    def stop(self) -> None:
        """Ask the loop to finish (from another thread; a signal sets :attr:`_signalled`)."""
        self._stop.set()

    def _on_signal(self, _number: int, _frame: object) -> None:
        # no lock here (Event.set takes one): a parent that dies sends PR_SET_PDEATHSIG once per
        # thread of its that ends, and a handler interrupted by the next signal while holding a
        # lock waits for it forever (seen: a monitor hung after the demo's kill -9)
        self._signalled = True

    def run(
        self,
        *,
        lifetime_s: float | None = None,
        ready: Callable[[str], None] | None = None,
        tick: Callable[[], None] | None = None,
    ) -> None:
        """Serve until stopped, SIGTERM/SIGINT arrives, or ``lifetime_s`` passes; then close the session.

        :param ready: called once serving, with where the session listens and its credentials
            (:func:`~pomsrl.transport.session.describe`), for the service's ready line.
        :param tick: called every POLL_S from the main thread (a service's own checks).
        """
        previous = {}
        if threading.current_thread() is threading.main_thread():
            for number in (signal.SIGTERM, signal.SIGINT):
                previous[number] = signal.signal(number, self._on_signal)
        deadline = None if lifetime_s is None else time.monotonic() + lifetime_s
        try:
            if ready is not None:
                ready(describe(self._config))
            while not self._stop.wait(POLL_S) and not self._signalled:
                if tick is not None:
                    tick()
                if deadline is not None and time.monotonic() > deadline:
                    logger.info("lifetime of %.1f s reached: stopping", lifetime_s)
                    break
        finally:
            self._stop.set()
            self._close()
            # after a signal, more of its burst may come (see _on_signal) while the process ends:
            # the caller's handler (the CLI raises Terminated) would cut a close short (a session
            # left open keeps zenoh-python's callback threads, and so the process, alive) or print
            # a traceback from the interpreter's exit, so ours stays
            if not self._signalled:
                for number, handler in previous.items():
                    signal.signal(number, handler)

    def _close(self) -> None:
        """Undeclare what the loop declared and close the session."""
        # let a message being handled finish, but not forever: a handler stuck in native code
        # (an FMU that never returns) must not keep the service from stopping
        if not self._lock.acquire(timeout=STUCK_S):
            logger.error(
                "a message handler has been busy for over %.0f s (stuck in native code?): exiting without it",
                STUCK_S,
            )
            os._exit(STUCK_EXIT)
        try:
            for entity in self._declared:
                entity.undeclare()
        finally:
            self._lock.release()
        self.session.close()


def error_reply(source: protocol.Source, payload: bytes, text: str) -> protocol.Error:
    """The ERROR that tells the sender of ``payload`` what was wrong, with its (episode, step) if readable."""
    try:
        _, episode, step = protocol.peek(payload)
    except ProtocolError:  # an unreadable header: the sender can only be told by key
        episode, step = 0, 0
    return protocol.Error(episode, step, source, text)
