"""The co-simulation process: ``pomsrl cosim serve SCENARIO``.

It serves one (run, worker): RESET and ACTION requests arrive on ``pomsrl/<run>/<worker>/action``;
each is answered with an EPISODE_START or STEP on ``.../signals`` carrying the same (episode,
step), which the monitor and the agent both receive. A request that does not fit (bad bytes,
another episode, a step out of order, the wrong number of actions) is dropped and answered with
an ERROR on ``.../error``; an FMU failure ends the episode with a FAILED step naming the
instance. The process announces itself with a liveliness token on ``.../alive/cosim``.
"""

from __future__ import annotations

import ctypes
import faulthandler
import json
import logging
import math
import os
import sys
from collections.abc import Callable
from contextlib import ExitStack, suppress
from dataclasses import dataclass, field, replace
from types import FrameType
from typing import TYPE_CHECKING

import numpy as np

from pomsrl.cosim.errors import CosimError, FMUStepError, ScenarioError
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import load_scenario
from pomsrl.errors import PomsrlError
from pomsrl.transport import protocol
from pomsrl.transport.errors import ProtocolError
from pomsrl.transport.keys import Keys
from pomsrl.transport.service import ServiceLoop, error_reply
from pomsrl.transport.session import ZenohSettings, open_session

if TYPE_CHECKING:
    import zenoh

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class CosimServiceConfig:
    """Everything ``pomsrl cosim serve`` needs."""

    scenario: str
    run: str = "default"
    worker: str = "0"
    zenoh: ZenohSettings = field(default_factory=ZenohSettings)
    lifetime_s: float | None = None
    """Stop after this many seconds (tests, demos); None = until SIGTERM/SIGINT."""
    envs: int = 1
    """Environments of this worker: BATCH_* messages step all of them at once; RESET/ACTION use the first."""


class CosimService:
    """Answers the requests of one worker with its :class:`~cosim.master.CoSimulation` (s)."""

    def __init__(
        self,
        sims: list[CoSimulation],
        keys: Keys,
        loop: ServiceLoop,
        progress: ctypes.Array[ctypes.c_int64] | None = None,
    ) -> None:
        self.sims, self.sim, self.keys, self.loop = sims, sims[0], keys, loop
        self.progress = progress
        self.episode: int | None = None
        self.running = False
        self.batch = _Batch(sims)
        self._signals = loop.publisher(keys.signals)
        self._errors = loop.publisher(keys.error)

    def handle(self, key: str, payload: bytes) -> None:
        """Handle one request; bad ones are logged, dropped and answered with an ERROR."""
        try:
            message = protocol.decode(payload)
            reply: protocol.EpisodeStart | protocol.StepResult | protocol.BatchStep
            if self.progress is not None:  # for the supervisor's crash report
                self.progress[1], self.progress[2] = message.episode, message.step
            if isinstance(message, protocol.Reset):
                reply = self._reset(message)
            elif isinstance(message, protocol.Action):
                reply = self._step(message)
            elif isinstance(message, protocol.BatchReset):
                reply = self.batch.reset(message)
            elif isinstance(message, protocol.BatchAction):
                reply = self.batch.step(message)
            else:
                raise ProtocolError(
                    f"{type(message).__name__} is not a request the cosim takes "
                    "(it takes RESET, ACTION, BATCH_RESET and BATCH_ACTION)"
                )
        except (ProtocolError, CosimError) as error:
            self._refuse(key, payload, str(error))
            return
        except Exception as error:  # a bug below us must not take the service down with it
            logger.exception("request on %s failed unexpectedly", key)
            self.running = False
            self._refuse(key, payload, f"internal error {type(error).__name__}: {error} (a bug: please report it)")
            return
        self._signals.put(protocol.encode(reply))

    def _refuse(self, key: str, payload: bytes, reason: str) -> None:
        text = f"cosim {self.keys.run}/{self.keys.worker}: dropped a message on {key}: {reason}"
        logger.warning("%s", text)
        self._errors.put(protocol.encode(error_reply(protocol.Source.COSIM, payload, text)))

    def _reset(self, message: protocol.Reset) -> protocol.EpisodeStart:
        try:  # refused before anything changes: a bad RESET leaves the running episode as it was
            self.sim.start_values(message.seed, message.overrides)
        except ScenarioError as error:
            raise ProtocolError(f"RESET of episode {message.episode}: {error}") from None
        self.running = False
        signals = self.sim.reset(message.seed, message.overrides)
        self.episode, self.running = message.episode, True
        logger.info("episode %d (seed %s) started", message.episode, message.seed)
        return protocol.EpisodeStart(
            message.episode, self.sim.time, signals, self.sim.signal_names, self.sim.dt, self.sim.scenario.steps
        )

    def _step(self, message: protocol.Action) -> protocol.StepResult:
        expected = self.sim.step_index + 1
        if not self.running or message.episode != self.episode:
            state = f"episode {self.episode} is running" if self.running else "no episode is running"
            raise ProtocolError(
                f"action for episode {message.episode} step {message.step}, but {state}: send RESET first"
            )
        if message.step != expected:
            raise ProtocolError(
                f"action for step {message.step} out of order: episode {self.episode} expects step {expected}"
            )
        if len(message.values) != len(self.sim.action_names):
            raise ProtocolError(
                f"{len(message.values)} action values, the scenario has "
                f"{len(self.sim.action_names)} ({', '.join(self.sim.action_names)})"
            )
        bad = [name for name, value in zip(self.sim.action_names, message.values) if not math.isfinite(value)]
        if bad:
            raise ProtocolError(f"action {', '.join(bad)} is not finite ({message.values!r}): nothing was applied")
        try:
            signals = self.sim.step(message.values)
        except FMUStepError as failure:
            self.running = False
            logger.error("episode %d: %s", self.episode, failure)
            text = json.dumps({"instance": failure.instance, "time": failure.time, "message": str(failure)})
            return protocol.StepResult(message.episode, message.step, self.sim.time, protocol.Status.FAILED, (), text)
        status, text = protocol.Status.RUNNING, ""
        if self.sim.terminated_by is not None:
            status, text = protocol.Status.TERMINATED, self.sim.terminated_by
        elif self.sim.at_stop_time:
            status = protocol.Status.TRUNCATED
        self.running = status is protocol.Status.RUNNING
        return protocol.StepResult(message.episode, message.step, self.sim.time, status, signals, text)


class _Batch:
    """All environments of the worker, stepped by one BATCH_ACTION (episodes start together)."""

    def __init__(self, sims: list[CoSimulation]) -> None:
        self.sims = sims
        self.episode: int | None = None
        self.step_index = 0
        self.status = np.zeros(len(sims), dtype=np.uint8)
        self.signals = np.zeros((len(sims), len(sims[0].signal_names)))

    def reset(self, message: protocol.BatchReset) -> protocol.BatchStep:
        if len(message.seeds) != len(self.sims):
            raise ProtocolError(
                f"BATCH_RESET with {len(message.seeds)} seeds, this worker has {len(self.sims)} "
                "environments (pomsrl cosim serve --envs)"
            )
        self.episode = None
        for i, (sim, seed) in enumerate(zip(self.sims, message.seeds)):
            self.signals[i] = sim.reset(seed)
        self.status[:] = protocol.Status.RUNNING
        self.episode, self.step_index = message.episode, 0
        sim = self.sims[0]
        metadata = {"signals": list(sim.signal_names), "dt": sim.dt, "steps": sim.scenario.steps}
        return protocol.BatchStep(message.episode, 0, self.status.copy(), self.signals.copy(), metadata)

    def step(self, message: protocol.BatchAction) -> protocol.BatchStep:
        if message.episode != self.episode:
            raise ProtocolError(
                f"batch action for episode {message.episode}, but the batch runs episode "
                f"{self.episode}: send BATCH_RESET first"
            )
        if message.step != self.step_index + 1:
            raise ProtocolError(
                f"batch action for step {message.step} out of order: expected step {self.step_index + 1}"
            )
        expected = (len(self.sims), len(self.sims[0].action_names))
        if message.actions.shape != expected:
            raise ProtocolError(f"batch actions of shape {message.actions.shape}, this worker takes {expected}")
        if not np.isfinite(message.actions).all():
            raise ProtocolError("batch actions hold NaN or infinite values: nothing was applied")
        for i in np.flatnonzero(self.status == protocol.Status.RUNNING):
            sim = self.sims[i]
            try:
                self.signals[i] = sim.step(message.actions[i].tolist())
            except FMUStepError as failure:
                logger.error("batch episode %d, environment %d: %s", self.episode, i, failure)
                self.status[i] = protocol.Status.FAILED
                continue
            if sim.terminated_by is not None:
                self.status[i] = protocol.Status.TERMINATED
            elif sim.at_stop_time:
                self.status[i] = protocol.Status.TRUNCATED
        self.step_index = message.step
        return protocol.BatchStep(message.episode, message.step, self.status.copy(), self.signals.copy())


CRASH_REPORT_S = 0.5
"""How long the supervisor keeps its session open so that the crash report is delivered."""


def supervise(config: CosimServiceConfig, log_level: int = logging.WARNING) -> int:
    """Run :func:`serve` in a spawned child process and report how it ended; returns an exit code.

    An FMU is native code: if it crashes (a segfault) it takes its process with it, and the
    Python code in that process can say nothing. The child therefore marks, in shared memory,
    the instance whose FMI calls it is about to make and the (episode, step) it serves; when the
    child dies from a signal, this parent opens its own Zenoh session and publishes an ERROR for
    that (episode, step) naming the instance, so the agent's error says which FMU crashed.
    SIGTERM and SIGINT are forwarded to the child, which shuts down as usual.
    """
    import multiprocessing
    import signal

    from pomsrl.transport.session import build_config

    Keys(config.run, config.worker)  # bad input is refused here, with the CLI's message, not in the child
    load_scenario(config.scenario)
    build_config(config.zenoh)
    if config.envs < 1:
        raise CosimError(f"--envs must be >= 1, got {config.envs}")
    context = multiprocessing.get_context("spawn")  # fork would copy Zenoh's threads (DESIGN.md)
    progress = context.RawArray(ctypes.c_int64, 3)  # instance index, episode, step
    progress[0] = -1
    # The supervisor's own session is opened first and stays up, so the peers learn its locator
    # (gossip) while all is well and a crash report reaches them at once.
    with open_session(_supervisor_settings(replace(config.zenoh, role="cosim"))) as session:
        child = context.Process(target=_serve_child, args=(config, progress, log_level), name="pomsrl-cosim")
        child.start()

        def forward(number: int, _frame: FrameType | None) -> None:
            if child.is_alive() and child.pid is not None:
                os.kill(child.pid, number)

        previous = {number: signal.signal(number, forward) for number in (signal.SIGTERM, signal.SIGINT)}
        try:
            child.join()
        finally:
            for number, handler in previous.items():
                signal.signal(number, handler)
        code = child.exitcode if child.exitcode is not None else 1
        if code < 0 and -code not in (signal.SIGTERM, signal.SIGINT):
            _report_crash(session, config, progress, signal.Signals(-code).name)
            return 128 - code
    return code


def _supervisor_settings(settings: ZenohSettings) -> ZenohSettings:
    """The child's settings with the listen ports left to the system (the child holds the given ones)
    and the child's endpoints added to those the supervisor connects to."""
    listen = tuple(endpoint.rsplit(":", 1)[0] + ":0" for endpoint in settings.listen)
    return replace(settings, listen=listen, connect=settings.connect + settings.listen)


def _serve_child(config: CosimServiceConfig, progress: ctypes.Array[ctypes.c_int64], log_level: int) -> None:
    """The child of :func:`supervise`: the real service, dying with its parent."""
    import signal

    logging.basicConfig(level=log_level, format="%(levelname)s %(name)s: %(message)s")
    with suppress(OSError, AttributeError):  # Linux: SIGTERM when the supervisor dies, so no orphan keeps serving
        ctypes.CDLL(None).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    ready = lambda: print(f"cosim ready: run {config.run} worker {config.worker}", flush=True)
    try:
        serve(config, ready=ready, progress=progress)
    except PomsrlError as error:
        print(f"pomsrl cosim serve: error: {error}", file=sys.stderr)
        sys.exit(1)


def _report_crash(
    session: zenoh.Session, config: CosimServiceConfig, progress: ctypes.Array[ctypes.c_int64], signal_name: str
) -> None:
    """Publish the ERROR that names the instance the dead child was stepping."""
    import time

    scenario = load_scenario(config.scenario)
    names = list(scenario.instances)
    index, episode, step = int(progress[0]), int(progress[1]), int(progress[2])
    if 0 <= index < len(names):
        instance = scenario.instances[names[index]]
        where = f"in instance {instance.name!r} ({instance.fmu.name})"
    else:
        where = "outside any FMU call"
    text = (
        f"{protocol.CRASH_REPORT_PREFIX} from {signal_name} {where} during episode {episode} step {step}; "
        "an FMU crashed in native code (see the cosim log for its stack); restart the cosim to continue"
    )
    logger.error("%s", text)
    keys = Keys(config.run, config.worker)
    session.put(keys.error, protocol.encode(protocol.Error(episode, step, protocol.Source.COSIM, text)))
    time.sleep(CRASH_REPORT_S)  # let it be delivered before the session closes


def serve(
    config: CosimServiceConfig,
    ready: Callable[[], None] | None = None,
    progress: ctypes.Array[ctypes.c_int64] | None = None,
) -> None:
    """Run the cosim service until SIGTERM/SIGINT or the lifetime ends.

    :param progress: optional shared int64 array [instance, episode, step] (see :func:`supervise`).
    """
    keys = Keys(config.run, config.worker)
    # an FMU that segfaults leaves the Python stack of the step in the log
    if not faulthandler.is_enabled() and sys.__stderr__ is not None:
        faulthandler.enable(sys.__stderr__)
    scenario = load_scenario(config.scenario)
    if config.envs < 1:
        raise CosimError(f"--envs must be >= 1, got {config.envs}")
    with ExitStack() as stack:
        sims = [stack.enter_context(CoSimulation(scenario)) for _ in range(config.envs)]
        for sim in sims:
            sim.progress = progress
        loop = ServiceLoop(
            open_session(replace(config.zenoh, role="cosim")), lambda key, payload: service.handle(key, payload)
        )
        service = CosimService(sims, keys, loop, progress)
        loop.subscribe(keys.action)
        token = loop.session.liveliness().declare_token(keys.cosim_token)  # noqa: F841 (lives with the session)
        logger.info("cosim serves %s for run %s worker %s", scenario.name, keys.run, keys.worker)
        loop.run(lifetime_s=config.lifetime_s, ready=ready)
