"""The agent's side of the distributed runtime: a backend that steps over Zenoh.

:class:`RemoteBackend` implements :class:`agents.backends.SimulationBackend` by sending RESET
and ACTION to ``pomsrl cosim serve`` and waiting for two replies with the same (episode, step):
the STEP from the cosim and the ROBUSTNESS from ``pomsrl monitor serve``. Replies are matched
by (episode, step) only; anything else that arrives (late, duplicated, forged stale replies) is
counted in :attr:`RemoteBackend.stale` and dropped.

Failures become errors within about a second (the session's lease is 1 s; a killed process's
liveliness token disappears within milliseconds): :class:`MonitorUnavailable`,
:class:`CosimUnavailable`, or :class:`~cosim.errors.FMUStepError` naming the instance, exactly
as the in-process backend raises it. With ``monitor_wait_s > 0`` the environment ends the
episode on a lost monitor instead, and the next reset waits that long for a monitor to return.
"""

from __future__ import annotations

import json
import logging
import random
import threading
import time
import weakref
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from pomsrl.cosim.errors import FMUStepError
from pomsrl.cosim.scenario import Scenario, StartValue
from pomsrl.errors import check_known_keys
from pomsrl.tasks.backends import Outcome
from pomsrl.transport import protocol
from pomsrl.transport.errors import CosimUnavailable, MonitorUnavailable, ProtocolError, RemoteRefused, TransportError
from pomsrl.transport.keys import MONITOR_TOKENS, Keys
from pomsrl.transport.session import ZenohSettings, open_session

if TYPE_CHECKING:
    import zenoh

logger = logging.getLogger(__name__)

SETTLE_S = 0.2
"""A monitor seen for less than this is given the rest of it to learn our subscriptions."""

NEW_MONITOR_LINK_S = 6.0
"""How long after a monitor appeared a RESET it did not answer is sent again: the cosim may not be
linked to it yet (Zenoh re-dials a configured endpoint every 1 to 4 s)."""

SUPERVISOR_WAIT_S = 3.0
"""How long a new client waits, once the cosim is seen, for the token of its supervisor."""

CRASH_REPORT_WAIT_S = 2.0
"""How long a client waits, once the cosim's token is gone, for its supervisor's crash report."""

_Reply = protocol.EpisodeStart | protocol.StepResult | protocol.BatchStep
"""What the cosim answers a request with on the signals key."""


@dataclass(frozen=True)
class RemoteConfig:
    """How the environment reaches its cosim and monitor processes (the env's ``zenoh`` table)."""

    run: str = "default"
    worker: str = "0"
    config: str | None = None
    """Zenoh JSON5 config file (default configs/zenoh/default.json5)."""
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    """Endpoints of the cosim and monitor processes (or a router)."""
    reply_timeout_s: float = 2.0
    """Longest wait for the replies of one step before the peer counts as unavailable."""
    connect_timeout_s: float = 20.0
    """Longest wait at start for the cosim and a monitor to appear."""
    monitor_wait_s: float = 0.0
    """0: a lost monitor raises MonitorUnavailable. > 0: the episode ends, reset waits this long."""
    credentials: str | None = None
    """Zenoh credentials file of the run (pomsrl.transport.auth); None = the per-user default, "none" = off."""

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> RemoteConfig:
        known = sorted(f.name for f in fields(cls))
        check_known_keys(values, known, "", TransportError, what="zenoh option")
        values = dict(values)
        for name in ("listen", "connect"):
            if isinstance(values.get(name), str):
                values[name] = (values[name],)
            values[name] = tuple(values.get(name, ()))
        return cls(**values)


def monitor_differences(described: dict[str, Any], expected: dict[str, Any]) -> list[str]:
    """What a monitor's description has other than expected, one phrase per difference."""
    found = [
        f"{key} is {described.get(key)!r}, expected {value!r}"
        for key, value in expected.items()
        if key != "derived" and described.get(key) != value
    ]
    theirs = {signal["name"]: signal for signal in described.get("derived", [])}
    for signal in expected.get("derived", []):
        other = theirs.get(signal["name"])
        if other is None:
            found.append(f"it does not compute {signal['name']}")
        elif other != signal:
            found.append(f"its {signal['name']} is {other['description']!r}, expected {signal['description']!r}")
    return found


class RemoteBackend:
    """Reset and step over Zenoh (see the module docstring).

    :param config: run, worker and endpoints.
    :param scenario: the scenario the cosim serves (its signal and action names are checked).
    :param monitor_description: what the monitor must compute (``MonitorServiceConfig.describe()``);
        a monitor that reports anything else is refused with both descriptions in the message.
    """

    def __init__(self, config: RemoteConfig, scenario: Scenario, monitor_description: Mapping[str, Any]) -> None:
        self.config = config
        self.keys = Keys(config.run, config.worker)
        self.signal_names = tuple(scenario.signals)
        self.action_names = tuple(scenario.actions)
        self._expected_monitor = dict(monitor_description)
        self.stale = 0
        """Replies dropped because their (episode, step) was not the one awaited."""
        self._lock = threading.Lock()
        self._done = threading.Event()
        self._expect = (-1, -1)
        self._reply: _Reply | None = None
        self._rho: float | np.ndarray | None = None  # an array answers a batch request
        self._error: protocol.Error | None = None
        self._busy: tuple[protocol.Busy, float] | None = None  # the cosim's last "still in an FMI call", and when
        self._gone: protocol.Error | None = None  # a report that the cosim is gone outlives the request it came in
        self._cosim_alive = False
        self._supervisor_seen = False  # a cosim started by `pomsrl cosim serve` has a supervisor
        self._supervisor_lost = False
        self._monitors: dict[str, float] = {}
        self._monitors_checked_at = 0.0  # when the monitors' descriptions were last checked
        self._episode = random.SystemRandom().randrange(1, 2**31)
        self._step = 0
        self._signals: tuple[float, ...] = ()
        self.session = open_session(
            ZenohSettings(config.config, config.listen, config.connect, "agent", config.credentials)
        )
        # Closed at the latest when the interpreter exits: a Zenoh session still open then hangs
        # the process forever (its callback threads are non-daemon Python threads, which the
        # interpreter joins before atexit handlers run); seen when a script forgot env.close(),
        # or left through an uncaught CosimUnavailable.
        self._finalizer = weakref.finalize(self, _close_session, self.session)
        _OPEN.difference_update([f for f in _OPEN if not f.alive])
        _OPEN.add(self._finalizer)
        try:
            self._declare()
            self._wait_for_peers(config.connect_timeout_s)
        except BaseException:
            self.close()
            raise

    # -- set-up ----------------------------------------------------------------------------

    def _declare(self) -> None:
        import zenoh

        session, keys = self.session, self.keys
        self._entities = [
            session.declare_subscriber(keys.signals, self._on_signals),
            session.declare_subscriber(keys.robustness, self._on_robustness),
            session.declare_subscriber(keys.error, self._on_error),
            session.liveliness().declare_subscriber(keys.cosim_token, self._on_cosim_token, history=True),
            session.liveliness().declare_subscriber(keys.supervisor_token, self._on_supervisor_token, history=True),
            session.liveliness().declare_subscriber(MONITOR_TOKENS, self._on_monitor_token, history=True),
            session.liveliness().declare_token(keys.agent_token),
        ]
        self._actions = session.declare_publisher(
            keys.action, express=True, congestion_control=zenoh.CongestionControl.BLOCK
        )

    def _wait_for_peers(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not (self._cosim_alive and self._monitors):
            time.sleep(0.01)
        # pomsrl's cosim has a supervisor that reports crashes and freezes; its link to this process
        # forms through gossip, shortly after the cosim's: wait a little for it (a cosim without one,
        # e.g. a third party's, just costs this wait once)
        supervisor_deadline = min(deadline, time.monotonic() + SUPERVISOR_WAIT_S)
        while self._cosim_alive and not self._supervisor_seen and time.monotonic() < supervisor_deadline:
            time.sleep(0.01)
        where = (
            f"run {self.keys.run} worker {self.keys.worker} (connect endpoints {list(self.config.connect) or 'none'})"
        )
        if not self._cosim_alive:
            raise CosimUnavailable(
                f"no cosim process serves {where} after {timeout:g} s: start "
                f"`pomsrl cosim serve SCENARIO --run {self.keys.run} --worker {self.keys.worker}` "
                "and give its endpoint with --connect"
            )
        if not self._monitors:
            raise MonitorUnavailable(
                f"no monitor process reachable from {where} after {timeout:g} s: "
                "start `pomsrl monitor serve` and give its endpoint with --connect"
            )
        self._check_monitors()

    def _check_monitors(self) -> None:
        self._monitors_checked_at = time.monotonic()
        for reply in self.session.get(f"{MONITOR_TOKENS}/info", timeout=self.config.reply_timeout_s):
            if reply.ok is None:
                continue
            described = json.loads(reply.ok.payload.to_bytes())
            differences = monitor_differences(described, self._expected_monitor)
            if differences:
                raise TransportError(
                    f"the monitor at {reply.ok.key_expr} computes something else than this environment is "
                    f"configured for: {'; '.join(differences)}. Restart the monitor with the same --spec, "
                    "--scenario, --safe-distances and --param values"
                )

    # -- Zenoh callbacks (Zenoh's threads: decode, match, store; nothing else) ----------------

    def _match(self, data: bytes, topic: str) -> protocol.Message | None:
        try:
            message = protocol.decode(data)
        except ProtocolError as error:
            logger.warning("dropped an undecodable message on %s: %s", topic, error)
            return None
        if (message.episode, message.step) != self._expect:
            self.stale += 1
            logger.debug(
                "dropped a %s for episode %d step %d (awaiting %s)",
                type(message).__name__,
                message.episode,
                message.step,
                self._expect,
            )
            return None
        return message

    def _on_signals(self, sample: zenoh.Sample) -> None:
        with self._lock:
            message = self._match(sample.payload.to_bytes(), "signals")
            if (
                isinstance(message, (protocol.EpisodeStart, protocol.StepResult, protocol.BatchStep))
                and self._reply is None
            ):
                self._reply = message
                self._check_done()

    def _on_robustness(self, sample: zenoh.Sample) -> None:
        with self._lock:
            message = self._match(sample.payload.to_bytes(), "robustness")
            if isinstance(message, (protocol.Robustness, protocol.BatchRobustness)) and self._rho is None:
                self._rho = message.rho
                self._check_done()

    def _on_error(self, sample: zenoh.Sample) -> None:
        with self._lock:
            data = sample.payload.to_bytes()
            report = self._supervisor_report(data)
            message = report or self._match(data, "error")
            self._gone = report or self._gone
            if isinstance(message, protocol.Error):
                self._error = message
                self._done.set()
            elif isinstance(message, protocol.Busy):
                self._busy = (message, time.monotonic())
                self._done.set()

    def _supervisor_report(self, data: bytes) -> protocol.Error | None:
        """A report that the cosim is gone, for the current episode whatever its step: the
        supervisor knows the last step its child took, not the one this process waits for."""
        try:
            message = protocol.decode(data)
        except ProtocolError:
            return None
        if (
            isinstance(message, protocol.Error)
            and message.source is protocol.Source.COSIM
            and message.text.startswith(protocol.SUPERVISOR_REPORTS)
            and message.episode == self._expect[0]
        ):
            return message
        return None

    def _on_cosim_token(self, sample: zenoh.Sample) -> None:
        import zenoh

        with self._lock:
            self._cosim_alive = sample.kind == zenoh.SampleKind.PUT
            self._done.set()

    def _on_supervisor_token(self, sample: zenoh.Sample) -> None:
        import zenoh

        with self._lock:
            alive = sample.kind == zenoh.SampleKind.PUT
            self._supervisor_lost = self._supervisor_seen and not alive
            self._supervisor_seen = self._supervisor_seen or alive
            self._done.set()

    def _on_monitor_token(self, sample: zenoh.Sample) -> None:
        import zenoh

        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._monitors[str(sample.key_expr)] = time.monotonic()
            else:
                self._monitors.pop(str(sample.key_expr), None)
            self._done.set()

    def _check_done(self) -> None:
        reply = self._reply
        if reply is None:
            return
        failed = isinstance(reply, protocol.StepResult) and reply.status is protocol.Status.FAILED
        if failed or self._rho is not None:
            self._done.set()

    # -- requests --------------------------------------------------------------------------

    def _exchange(self, request: protocol.Message) -> tuple[_Reply, float | np.ndarray]:
        with self._lock:
            self._expect = (request.episode, request.step)
            self._reply, self._rho, self._error, self._busy = None, None, self._gone, None
            self._done.clear()
        self._actions.put(protocol.encode(request))
        deadline = time.monotonic() + self.config.reply_timeout_s
        while True:
            with self._lock:
                busy = self._busy
            if busy is not None:  # the cosim's supervisor says an FMI call is under way: silence starts anew
                deadline = max(deadline, busy[1] + self.config.reply_timeout_s)
            remaining = deadline - time.monotonic()
            signalled = remaining > 0 and self._done.wait(remaining)
            with self._lock:
                self._done.clear()
                reply, rho, error = self._reply, self._rho, self._error
                if self._busy is not busy:
                    continue  # a newer report: wait on
                where = (
                    f"episode {request.episode} step {request.step} of run {self.keys.run} worker {self.keys.worker}"
                )
                if error is not None:
                    if error.source is protocol.Source.MONITOR:
                        raise MonitorUnavailable(f"{where}: {error.text}")
                    if error.text.startswith(protocol.SUPERVISOR_REPORTS):  # the cosim supervisor's report
                        raise CosimUnavailable(f"{where}: {error.text}")
                    raise RemoteRefused(f"{where}: {error.text}")
                if self._supervisor_lost:
                    raise CosimUnavailable(
                        f"{where}: the supervisor of the cosim process is gone or frozen (its liveliness token "
                        "disappeared), so an FMU crash could no longer be reported; restart `pomsrl cosim serve`"
                    )
                if reply is not None and (
                    rho is not None or isinstance(reply, protocol.StepResult) and reply.status is protocol.Status.FAILED
                ):
                    return reply, rho if rho is not None else float("nan")
                cosim_gone = reply is None and not self._cosim_alive
            if cosim_gone:
                raise CosimUnavailable(f"{where}: {self._crash_report()}")
            with self._lock:
                if rho is None and not self._monitors:
                    raise MonitorUnavailable(
                        f"{where}: no monitor is alive (its liveliness token disappeared: "
                        "killed or stopped) before it answered"
                    )
                if not signalled:
                    missing = "the cosim's signals" if reply is None else "the monitor's robustness"
                    error_type = CosimUnavailable if reply is None else MonitorUnavailable
                    last = f"; the cosim last said: {busy[0].text}" if busy is not None and reply is None else ""
                    raise error_type(f"{where}: no reply ({missing}) within {self.config.reply_timeout_s:g} s{last}")

    def _crash_report(self) -> str:
        """Why the cosim is gone: its supervisor's report naming the FMU, if it comes soon."""
        deadline = time.monotonic() + CRASH_REPORT_WAIT_S
        while time.monotonic() < deadline:
            with self._lock:
                error = self._error
            if error is not None and error.text.startswith(protocol.SUPERVISOR_REPORTS):
                return error.text
            self._done.wait(0.02)
        return "the cosim process is gone (its liveliness token disappeared: crashed or stopped) before it answered"

    def reset(self, seed: int, overrides: Mapping[str, StartValue] | None) -> Outcome:
        reply, rho = self._start_episode(lambda episode: protocol.Reset(episode, seed, dict(overrides or {})))
        if not isinstance(reply, protocol.EpisodeStart):
            raise ProtocolError(f"the cosim answered a RESET with {type(reply).__name__}, expected EPISODE_START")
        rho = _single_rho(rho, "RESET")
        if reply.signal_names != self.signal_names:
            raise TransportError(
                f"the cosim of run {self.keys.run} worker {self.keys.worker} serves the signals "
                f"{', '.join(reply.signal_names)}, the local scenario has {', '.join(self.signal_names)}: "
                "start both from the same scenario file"
            )
        self._signals = reply.signals
        return Outcome(reply.signals, rho, reply.time, 0, None)

    def step(self, action: Sequence[float]) -> Outcome:
        self._step += 1
        reply, rho = self._exchange(protocol.Action(self._episode, self._step, tuple(action)))
        if not isinstance(reply, protocol.StepResult):
            raise ProtocolError(f"the cosim answered step {self._step} with {type(reply).__name__}, expected STEP")
        rho = _single_rho(rho, f"step {self._step}")
        if reply.status is protocol.Status.FAILED:
            failure = json.loads(reply.text)
            raise FMUStepError(failure["message"], instance=failure["instance"], time=failure["time"])
        self._signals = reply.signals
        ended_by = reply.text if reply.status is protocol.Status.TERMINATED else None
        return Outcome(reply.signals, rho, reply.time, reply.step, ended_by)

    def _start_episode(self, request: Callable[[int], protocol.Message]) -> tuple[_Reply, float | np.ndarray]:
        """Send the RESET ``request(episode)`` of a new episode and return its replies.

        A monitor that appeared moments ago answers the agent but may not yet hear the cosim,
        whose link to it forms on its own schedule: its robustness for the RESET then never
        comes. Such a RESET is sent again, as a new episode, for up to NEW_MONITOR_LINK_S after
        the monitor appeared (measured: 1 restart in 36 under load needed it).
        """
        self._await_monitor()
        while True:
            self._episode = self._episode % (2**32 - 1) + 1
            self._step = 0
            try:
                return self._exchange(request(self._episode))
            except MonitorUnavailable as error:
                newest = self._newest_monitor_seen()
                if newest is None or time.monotonic() - newest > NEW_MONITOR_LINK_S:
                    raise
                logger.info(
                    "%s; the monitor appeared %.1f s ago: sending the RESET again", error, time.monotonic() - newest
                )

    def _newest_monitor_seen(self) -> float | None:
        """When (``time.monotonic()``) the most recently appeared live monitor appeared; None without one."""
        with self._lock:
            return max(self._monitors.values(), default=None)

    def _await_monitor(self) -> None:
        """Before an episode: wait for a monitor (``monitor_wait_s``) and let a new one settle."""
        deadline = time.monotonic() + self.config.monitor_wait_s
        while not self._monitors and time.monotonic() < deadline:
            time.sleep(0.02)
        newest = self._newest_monitor_seen()
        if newest is not None and time.monotonic() - newest < SETTLE_S:
            time.sleep(SETTLE_S - (time.monotonic() - newest))
        if newest is not None and newest > self._monitors_checked_at:
            self._check_monitors()  # a replacement monitor must compute the same spec too

    @property
    def episode(self) -> int:
        """The id of the current (or last) episode on the wire."""
        return self._episode

    @property
    def supervisor_linked(self) -> bool:
        """True while this process sees the cosim's supervisor, i.e. a crash or freeze of the cosim
        would be reported here by name (without it, only as "the cosim process is gone")."""
        with self._lock:
            return self._supervisor_seen and not self._supervisor_lost

    @property
    def waits_for_monitor(self) -> bool:
        """True when a lost monitor should end the episode instead of raising."""
        return self.config.monitor_wait_s > 0

    def signal_dict(self) -> dict[str, float]:
        return dict(zip(self.signal_names, self._signals))

    def close(self) -> None:
        self._finalizer()


class BatchRemote(RemoteBackend):
    """All environments of a worker served by ``pomsrl cosim serve --envs N``, one message each way.

    The episodes of a batch start together (:meth:`reset_batch`); an environment whose episode
    ended keeps its status and last signals, with NaN robustness, until the next reset. This is
    the throughput path (benchmarks/zenoh_step.py): one round trip carries N env-steps.
    """

    def reset_batch(self, seeds: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Start an episode in every environment; returns signals ``(n, m)`` and rho ``(n,)``."""
        reply, rho = self._start_episode(lambda episode: protocol.BatchReset(episode, tuple(int(s) for s in seeds)))
        return self._checked(reply).signals, _batch_rho(rho)

    def step_batch(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply ``actions`` (physical units, ``(n, n_actions)``); returns status, signals, rho."""
        self._step += 1
        reply, rho = self._exchange(protocol.BatchAction(self._episode, self._step, np.asarray(actions, dtype=float)))
        batch = self._checked(reply)
        return batch.status, batch.signals, _batch_rho(rho)

    def _checked(self, reply: _Reply) -> protocol.BatchStep:
        if not isinstance(reply, protocol.BatchStep):
            raise ProtocolError(f"the cosim answered a batch request with {type(reply).__name__}, expected BATCH_STEP")
        return reply


def _close_session(session: zenoh.Session) -> None:
    """Close ``session`` unless it is closed already (RemoteBackend's finaliser, also at exit)."""
    if not session.is_closed():
        session.close()


_OPEN: set[weakref.finalize] = set()
"""Finalisers of the sessions (still) open, closed by :func:`_close_all` as the interpreter exits."""


def _close_all() -> None:
    for finalizer in list(_OPEN):
        finalizer()


# before the interpreter joins non-daemon threads (plain atexit would run after, too late)
threading._register_atexit(_close_all)  # type: ignore[attr-defined]


def _single_rho(rho: float | np.ndarray, request: str) -> float:
    """The robustness of a single-environment request (a batch's array here is a protocol error)."""
    if isinstance(rho, np.ndarray):
        raise ProtocolError(f"the monitor answered {request} with BATCH_ROBUSTNESS, expected ROBUSTNESS")
    return rho


def _batch_rho(rho: float | np.ndarray) -> np.ndarray:
    """The robustness array of a batch request (one float here is a protocol error)."""
    if not isinstance(rho, np.ndarray):
        raise ProtocolError("the monitor answered a batch request with ROBUSTNESS, expected BATCH_ROBUSTNESS")
    return rho
