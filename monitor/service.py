"""The monitor process: ``pomsrl monitor serve --spec SPEC``.

The service is generic: it monitors the formula it is given, with the derived signals it is
given (:class:`~pomsrl.monitor.derived.DerivedSignal`), and knows nothing of cars; the command
line builds the case study's safe distances and hands them in.

One process serves every run and worker at once: it subscribes to ``pomsrl/*/*/signals`` and
keeps one :class:`~monitor.online.OnlineMonitor` state per (run, worker, episode), created by
the EPISODE_START of the episode (the first signal) and dropped at its last step, its failure,
or when the worker starts another episode. Each STEP is answered with a ROBUSTNESS on
``pomsrl/<run>/<worker>/robustness`` carrying the same (episode, step). A step out of order,
of an episode it never saw start, or bad bytes is dropped and answered with an ERROR.

The process announces itself with a liveliness token ``pomsrl/_service/monitor/<zid>`` and
answers queries on ``.../<zid>/info`` with its spec (JSON), so an agent can check that the
monitor computes what its configuration says.

Fault injection (:class:`FaultInjection`, for the delayed-reply tests only) sends each reply
after a random delay from a second thread and, with some probability, first a forged stale
reply (a step already answered, with a wrong value) that a correct client must ignore.
"""

from __future__ import annotations

import heapq
import json
import logging
import random
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from pomsrl.monitor import BatchMonitor, DerivedSignal, OnlineMonitor, parse
from pomsrl.monitor.errors import MonitorError
from pomsrl.monitor.program import lower
from pomsrl.monitor.resolve import resolve
from pomsrl.transport import protocol
from pomsrl.transport.errors import ProtocolError, TransportError
from pomsrl.transport.keys import ALL_SIGNALS, Keys, monitor_token
from pomsrl.transport.service import ServiceLoop, error_reply
from pomsrl.transport.session import ZenohSettings, build_config

if TYPE_CHECKING:
    import zenoh

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class FaultInjection:
    """Deliberate delays and forged stale replies (tests of the reply matching)."""

    delay_max_s: float = 0.0
    """Each reply waits a uniform random time in [0, delay_max_s]."""
    stale_p: float = 0.0
    """Probability of a forged reply for the previous step (wrong value) before the real one."""
    seed: int = 0


@dataclass(frozen=True)
class MonitorServiceConfig:
    """Everything ``pomsrl monitor serve`` needs."""

    spec: str
    """The pSTL formula to monitor."""
    derived: tuple[DerivedSignal, ...] = ()
    """Signals the spec reads that the monitor computes from the received ones."""
    zenoh: ZenohSettings = field(default_factory=ZenohSettings)
    max_workers: int = 4096
    """Bound on live episode states; the least recently used is dropped beyond it."""
    max_state_mb: float = 64.0
    """Bound on the memory of all live and pooled monitor states together (the least recently
    used live state is dropped beyond it); one state is bounded by MAX_STATE_SAMPLES anyway."""
    lifetime_s: float | None = None
    faults: FaultInjection = field(default_factory=FaultInjection)

    def describe(self) -> dict[str, object]:
        """What the monitor computes, as its info queryable reports it."""
        return describe_monitor(self.spec, self.derived)


def describe_monitor(spec: str, derived: tuple[DerivedSignal, ...] | list[DerivedSignal]) -> dict[str, object]:
    """The description a monitor reports and an agent checks: the spec in canonical text and
    each derived signal's name, inputs and description.

    Two monitors compute the same robustness when their descriptions are equal, so a derived
    signal's description must say everything its values depend on (the case study's safe
    distances list their resolved limits).
    """
    return {
        "protocol": protocol.PROTOCOL_VERSION,
        "spec": str(parse(spec)),
        "derived": [
            {"name": s.name, "inputs": list(s.inputs), "description": s.description}
            for s in sorted(derived, key=lambda s: s.name)
        ],
    }


POOL_SIZE = 16
"""Most finished monitor states kept for reuse (per kind: single and batched)."""


def _state_bytes(monitor: OnlineMonitor | BatchMonitor) -> int:
    """The memory a monitor's state arrays take (what grows with the windows over dt)."""
    kernel, program = monitor._kernel, monitor.program
    arrays = (kernel.dstate, kernel.istate, kernel.slots, kernel.inputs, program.dstate_init, program.istate_init)
    return sum(array.nbytes for array in arrays)


@dataclass
class _Episode:
    episode: int
    next_step: int
    monitor: OnlineMonitor
    index: tuple[int, ...]
    names: tuple[str, ...]
    size: int = 0
    """Bytes of the monitor's state arrays (:func:`_state_bytes`)."""


EVICTED_KEPT = 4096
"""How many evicted episodes the monitor remembers, to tell their agents why their steps fail."""


@dataclass
class _BatchEpisode:
    episode: int
    next_step: int
    monitor: BatchMonitor
    columns: dict[str, int]
    ended: np.ndarray
    width: int


class MonitorService:
    """Turns signal messages into robustness replies (see the module docstring)."""

    def __init__(self, config: MonitorServiceConfig, loop: ServiceLoop) -> None:
        self.config, self.loop = config, loop
        self.formula = parse(config.spec)
        self.derived = list(config.derived)
        self.episodes: OrderedDict[tuple[str, str], _Episode] = OrderedDict()
        self.batches: OrderedDict[tuple[str, str], _BatchEpisode] = OrderedDict()
        self._free_batches: OrderedDict[tuple[float, int], list[BatchMonitor]] = OrderedDict()
        self._free: OrderedDict[float, list[OnlineMonitor]] = OrderedDict()
        self._resolved = resolve(self.formula, self.derived)
        self.measured = self._resolved.measured
        """Signals every episode start must name (known before any monitor is built)."""
        self.state_bytes = 0
        """Memory of the live and pooled monitor states (bounded by max_state_mb)."""
        self.evicted: OrderedDict[tuple[str, str], tuple[int, str]] = OrderedDict()
        """(run, worker) -> (episode, why) of the last EVICTED_KEPT episodes dropped for the bounds."""
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._sender = _DelayedSender(self._put, config.faults) if config.faults.delay_max_s > 0 else None

    def handle(self, key: str, payload: bytes) -> None:
        """Handle one signal message; bad ones are logged, dropped and answered with an ERROR."""
        try:
            keys = Keys.from_key(key)
        except TransportError as error:
            logger.warning("dropped a message on %s: %s", key, error)
            return
        try:
            reply = self._answer(keys, protocol.decode(payload))
        except (ProtocolError, MonitorError) as error:
            self._refuse(keys, key, payload, str(error))
            return
        except Exception as error:  # a bug must not take down the monitor of every other run
            logger.exception("message on %s failed unexpectedly", key)
            self._refuse(
                keys, key, payload, f"internal error {type(error).__name__}: {error} (a bug: please report it)"
            )
            return
        if reply is None:
            return
        data = protocol.encode(reply)
        if self._sender is not None and isinstance(reply, protocol.Robustness):
            self._sender.send(keys.robustness, data, reply)
        else:
            self._put(keys.robustness, data)

    def _refuse(self, keys: Keys, key: str, payload: bytes, reason: str) -> None:
        text = f"monitor: dropped a message on {key}: {reason}"
        logger.warning("%s", text)
        self._put(keys.error, protocol.encode(error_reply(protocol.Source.MONITOR, payload, text)))

    def _answer(self, keys: Keys, message: protocol.Message) -> protocol.Robustness | protocol.BatchRobustness | None:
        worker = (keys.run, keys.worker)
        if isinstance(message, protocol.EpisodeStart):
            started, built = self._start(message)  # a refused start leaves the worker's episode as it was
            try:
                reply = self._first(started, message)
            except BaseException:  # and the pool: a state built for it goes, a pooled one goes back
                if built:
                    self._discard(started.monitor)
                else:
                    self._release(started.monitor)
                raise
            self._drop(worker)
            self._keep(worker, started)
            return reply
        if isinstance(message, protocol.BatchStep):
            return self._batch(worker, message)
        if not isinstance(message, protocol.StepResult):
            raise ProtocolError(
                f"{type(message).__name__} is not a message the monitor takes on "
                "signals (it takes EPISODE_START, STEP and BATCH_STEP)"
            )
        state = self.episodes.get(worker)
        if state is None or state.episode != message.episode:
            dropped = self.evicted.get(worker)
            if dropped is not None and dropped[0] == message.episode:
                raise ProtocolError(
                    f"step {message.step} of episode {message.episode} of {keys.run}/{keys.worker}: this monitor "
                    f"dropped the episode's state earlier ({dropped[1]}); start a new episode"
                )
            raise ProtocolError(
                f"step {message.step} of episode {message.episode}, whose EPISODE_START this "
                "monitor never saw (was it started mid-episode?): the episode cannot be "
                "monitored; start a new one"
            )
        if message.step != state.next_step:
            raise ProtocolError(
                f"step {message.step} out of order: episode {message.episode} expects step {state.next_step}"
            )
        if message.status is protocol.Status.FAILED:
            self._drop(worker)
            return None
        return self._update(worker, state, message.episode, message.step, message.signals, message.status)

    def _start(self, message: protocol.EpisodeStart) -> tuple[_Episode, bool]:
        """A monitor state for ``message``, checked before anything is built or changed, and
        whether it was built for it (else taken from the pool)."""
        missing = [name for name in self.measured if name not in message.signal_names]
        if missing:
            raise ProtocolError(
                f"episode start lacks the signal(s) {', '.join(missing)} the spec needs "
                f"(it has {', '.join(message.signal_names)})"
            )
        pool = self._free.get(message.dt)
        built = not pool
        if pool:
            monitor = pool.pop()
        else:
            monitor = OnlineMonitor(self.formula, message.dt, derived=self.derived)  # SpecError beyond the limit
            self.state_bytes += _state_bytes(monitor)
        monitor.reset()
        names = tuple(monitor.signals)
        index = tuple(message.signal_names.index(name) for name in names)
        return _Episode(message.episode, 0, monitor, index, names, _state_bytes(monitor)), built

    def _first(self, state: _Episode, message: protocol.EpisodeStart) -> protocol.Robustness:
        """ROBUSTNESS of the first sample of a new episode (not yet kept)."""
        rho = state.monitor.update({name: message.signals[i] for name, i in zip(state.names, state.index)})
        state.next_step = 1
        return protocol.Robustness(message.episode, 0, rho)

    def _keep(self, worker: tuple[str, str], state: _Episode) -> None:
        """Make ``state`` the worker's episode; beyond the bounds, drop episodes of the run that
        holds the most (see :meth:`_victim`)."""
        self.episodes[worker] = state
        self.evicted.pop(worker, None)
        limit = self.config.max_state_mb * 2**20
        while self._free and self.state_bytes > limit:  # pooled states go first
            _, pool = self._free.popitem(last=False)
            self.state_bytes -= sum(_state_bytes(m) for m in pool)
        while len(self.episodes) > 1:
            by_memory = self.state_bytes > limit
            if not by_memory and len(self.episodes) <= self.config.max_workers:
                break
            victim, run_holds = self._victim(worker, by_memory)
            dropped = self.episodes.pop(victim)
            bound = (
                f"--max-state-mb {self.config.max_state_mb:g}"
                if by_memory
                else f"--max-workers {self.config.max_workers}"
            )
            why = (
                f"the monitor's bound {bound} was reached and run {victim[0]}, holding the most "
                f"({run_holds}), gave up its least recently used episode"
            )
            logger.warning("dropping the state of %s/%s episode %d: %s", *victim, dropped.episode, why)
            self.evicted[victim] = (dropped.episode, why)
            while len(self.evicted) > EVICTED_KEPT:
                self.evicted.popitem(last=False)
            self._discard(dropped.monitor)

    def _victim(self, newest: tuple[str, str], by_memory: bool) -> tuple[tuple[str, str], str]:
        """The episode to drop beyond a bound, fairly across runs: the least recently used one of
        the run holding the most state (bytes when over ``max_state_mb``, episodes when over
        ``max_workers``), never the one just started while another can go. So a run that floods
        the monitor with starts evicts its own episodes, not those of the other runs."""
        held: dict[str, list[int]] = {}
        for (run, _), episode in self.episodes.items():
            totals = held.setdefault(run, [0, 0])
            totals[0] += episode.size
            totals[1] += 1
        order = sorted(held, key=lambda run: held[run][0 if by_memory else 1], reverse=True)
        for run in order:
            for candidate in self.episodes:  # least recently used first
                if candidate[0] == run and candidate != newest:
                    size, count = held[run]
                    return candidate, f"{size / 2**20:.1f} MB in {count} episode(s)"
        return newest, f"{held[newest[0]][0] / 2**20:.1f} MB in 1 episode"

    def _release(self, monitor: OnlineMonitor) -> None:
        """Back to the pool (at most POOL_SIZE monitors in all; the oldest dt goes first)."""
        self._free.setdefault(monitor.dt, []).append(monitor)
        self._free.move_to_end(monitor.dt)
        while sum(len(pool) for pool in self._free.values()) > POOL_SIZE:
            dt, pool = next(iter(self._free.items()))
            self._discard(pool.pop(0))
            if not pool:
                del self._free[dt]

    def _discard(self, monitor: OnlineMonitor | BatchMonitor) -> None:
        # no reference cycle holds a monitor: its memory goes with the last reference
        self.state_bytes -= _state_bytes(monitor)

    def _update(
        self,
        worker: tuple[str, str],
        state: _Episode,
        episode: int,
        step: int,
        signals: tuple[float, ...],
        status: protocol.Status,
    ) -> protocol.Robustness:
        if len(signals) <= max(state.index):
            raise ProtocolError(f"step {step} carries {len(signals)} signals, the episode start named more")
        rho = state.monitor.update({name: signals[i] for name, i in zip(state.names, state.index)})
        state.next_step = step + 1
        self.episodes.move_to_end(worker)
        if status is not protocol.Status.RUNNING:
            self._drop(worker)
        return protocol.Robustness(episode, step, rho)

    def _batch(self, worker: tuple[str, str], message: protocol.BatchStep) -> protocol.BatchRobustness:
        """A batch: one BatchMonitor per worker, environments that ended get NaN."""
        n = message.signals.shape[0]
        if message.step == 0:
            names = message.metadata.get("signals")
            dt = message.metadata.get("dt")
            if (
                not isinstance(names, list)
                or len(names) != message.signals.shape[1]
                or not all(isinstance(name, str) for name in names)
                or isinstance(dt, bool)
                or not isinstance(dt, (int, float))
            ):
                raise ProtocolError("BATCH_STEP 0 needs metadata with one name per signal column and dt")
            missing = [name for name in self.measured if name not in names]
            if missing:
                raise ProtocolError(f"batch start lacks the signal(s) {', '.join(missing)} the spec needs")
            pool = self._free_batches.get((float(dt), n))
            if pool:
                monitor = pool.pop()
            else:
                self._check_batch_size(float(dt), n)
                monitor = BatchMonitor(self.formula, float(dt), n, derived=self.derived)
                self.state_bytes += _state_bytes(monitor)
            monitor.reset()
            state = _BatchEpisode(
                message.episode,
                0,
                monitor,
                {name: names.index(name) for name in monitor.signals},
                np.zeros(n, dtype=bool),
                len(names),
            )
            try:
                reply = self._batch_update(state, message)
            except BaseException:
                self._free_batches.setdefault((monitor.dt, n), []).append(monitor)
                raise
            self._drop_batch(worker)
            self.batches[worker] = state
            if len(self.batches) > self.config.max_workers:
                self._drop_batch(next(iter(self.batches)))
            if state.ended.all():
                self._drop_batch(worker)
            return reply
        else:
            found = self.batches.get(worker)
            if found is None or found.episode != message.episode:
                raise ProtocolError(
                    f"batch step {message.step} of episode {message.episode}, whose start this "
                    "monitor never saw: start a new batch episode"
                )
            state = found
            if message.step != state.next_step or message.signals.shape != (state.monitor.n, state.width):
                raise ProtocolError(
                    f"batch step {message.step} with signals {message.signals.shape} out of order "
                    f"or misshapen: expected step {state.next_step}, signals "
                    f"({state.monitor.n}, {state.width})"
                )
        reply = self._batch_update(state, message)
        self.batches.move_to_end(worker)
        if state.ended.all():
            self._drop_batch(worker)
        return reply

    def _batch_update(self, state: _BatchEpisode, message: protocol.BatchStep) -> protocol.BatchRobustness:
        rho = state.monitor.update({name: message.signals[:, column] for name, column in state.columns.items()}).copy()
        rho[state.ended] = np.nan
        state.ended |= message.status != protocol.Status.RUNNING
        rho[message.status == protocol.Status.FAILED] = np.nan
        state.next_step = message.step + 1
        return protocol.BatchRobustness(message.episode, message.step, rho)

    def _check_batch_size(self, dt: float, n: int) -> None:
        """Refuse a batch whose states would exceed the memory bound, before building it."""
        program = lower(self._resolved.formula, dt)  # SpecError beyond MAX_STATE_SAMPLES per environment
        needed = n * (program.dstate_init.nbytes + program.istate_init.nbytes)
        if needed > self.config.max_state_mb * 2**20:
            raise ProtocolError(
                f"a batch of {n} environments at dt = {dt:g} s needs {needed / 2**20:.0f} MB of monitor "
                f"state, more than --max-state-mb {self.config.max_state_mb:g}: use fewer environments "
                "per worker or a larger dt"
            )

    def _drop_batch(self, worker: tuple[str, str]) -> None:
        state = self.batches.pop(worker, None)
        if state is None:
            return
        key = (state.monitor.dt, state.monitor.n)
        self._free_batches.setdefault(key, []).append(state.monitor)
        self._free_batches.move_to_end(key)
        while sum(len(pool) for pool in self._free_batches.values()) > POOL_SIZE:
            oldest, pool = next(iter(self._free_batches.items()))
            self._discard(pool.pop(0))
            if not pool:
                del self._free_batches[oldest]

    def _drop(self, worker: tuple[str, str]) -> None:
        state = self.episodes.pop(worker, None)
        if state is not None:
            self._release(state.monitor)

    def _put(self, key: str, data: bytes) -> None:
        publisher = self._publishers.get(key)
        if publisher is None:
            publisher = self._publishers[key] = self.loop.publisher(key)
        publisher.put(data)

    def close(self) -> None:
        if self._sender is not None:
            self._sender.close()


class _DelayedSender:
    """Sends replies after random delays from its own thread (fault injection only)."""

    def __init__(self, put: Callable[[str, bytes], None], faults: FaultInjection) -> None:
        self._put, self._faults = put, faults
        self._rng = random.Random(faults.seed)
        self._heap: list[tuple[float, int, str, bytes]] = []
        self._count = 0
        self._wake = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="delayed-replies", daemon=True)
        self._thread.start()

    def send(self, key: str, data: bytes, reply: protocol.Robustness) -> None:
        due = time.monotonic() + self._rng.uniform(0.0, self._faults.delay_max_s)
        with self._wake:
            if reply.step > 0 and self._rng.random() < self._faults.stale_p:
                forged = protocol.Robustness(reply.episode, reply.step - 1, reply.rho + 1.0)
                self._push(due, key, protocol.encode(forged))
            self._push(due, key, data)
            self._wake.notify()

    def _push(self, due: float, key: str, data: bytes) -> None:
        self._count += 1
        heapq.heappush(self._heap, (due, self._count, key, data))

    def _run(self) -> None:
        with self._wake:
            while not self._closed:
                now = time.monotonic()
                while self._heap and self._heap[0][0] <= now:
                    _, _, key, data = heapq.heappop(self._heap)
                    self._put(key, data)
                timeout = self._heap[0][0] - now if self._heap else 0.1
                self._wake.wait(max(timeout, 0.0))

    def close(self) -> None:
        with self._wake:
            self._closed = True
            self._wake.notify()
        self._thread.join(timeout=1.0)


def serve(config: MonitorServiceConfig, ready: Callable[[str], None] | None = None) -> None:
    """Run the monitor service until SIGTERM/SIGINT or the lifetime ends.

    :param ready: called once serving, with where the monitor listens (see ServiceLoop.run).
    """
    settings = replace(config.zenoh, role="monitor")
    loop = ServiceLoop(build_config(settings), lambda key, payload: service.handle(key, payload))
    service = MonitorService(config, loop)
    zid = str(loop.session.zid())
    info = json.dumps(service.config.describe()).encode()
    info_key = f"{monitor_token(zid)}/info"
    loop.answer(info_key, lambda query: query.reply(info_key, info))
    loop.subscribe(ALL_SIGNALS)
    token = loop.session.liveliness().declare_token(monitor_token(zid))  # noqa: F841
    logger.info("monitor %s serves %s", zid, service.formula)
    try:
        loop.run(lifetime_s=config.lifetime_s, ready=ready)
    finally:
        service.close()
