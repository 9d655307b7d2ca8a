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
import multiprocessing.process
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

import numpy as np

from pomsrl import logsetup
from pomsrl.cosim import watch
from pomsrl.cosim.errors import CosimError, FMUStepError, ScenarioError
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import load_scenario
from pomsrl.errors import PomsrlError
from pomsrl.transport import protocol
from pomsrl.transport.errors import ProtocolError
from pomsrl.transport.keys import Keys
from pomsrl.transport.launch import die_with_parent, free_port
from pomsrl.transport.service import ServiceLoop, error_reply
from pomsrl.transport.session import LOOPBACK_ANY_PORT, ZenohSettings, build_config, open_session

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
    step_timeout_s: float = 10.0
    """Longest wall-clock time one FMI call may take before the supervisor kills the child and reports it."""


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

    def check_supervisor(self, pid: int | None) -> None:
        """Stop, telling the agent, when the supervising parent is stopped (frozen): it could no
        longer report a crash, and its token's lease would take longer to tell the agent."""
        if pid is None or not _stopped(pid):
            return
        episode, step = self.episode or 0, self.sim.step_index
        text = (
            f"{protocol.SUPERVISOR_FROZEN_PREFIX}: the supervisor (pid {pid}) of cosim {self.keys.run}/"
            f"{self.keys.worker} is stopped, so an FMU crash could no longer be reported; this cosim stops "
            "too; restart `pomsrl cosim serve`"
        )
        logger.error("%s", text)
        self._errors.put(protocol.encode(protocol.Error(episode, step, protocol.Source.COSIM, text)))
        time.sleep(CRASH_REPORT_S)
        self.loop.stop()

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


def supervise(config: CosimServiceConfig, verbosity: int = 0) -> int:
    """Run :func:`serve` in a spawned child process and report how it ended; returns an exit code.

    An FMU is native code: if it crashes (a segfault) it takes its process with it, and if it
    hangs no Python code can interrupt it. The child therefore marks, in shared memory, the
    instance whose FMI calls it is making and the (episode, step) it serves
    (:mod:`pomsrl.cosim.watch`), and this parent watches it every :data:`WATCH_S`:

    - the child died from a signal: an ERROR for that (episode, step) names the instance;
    - an FMI call has not returned after ``step_timeout_s``: the child is killed, and the ERROR
      names the instance and the limit;
    - the child is stopped (SIGSTOP, a debugger): reported at once, and the child is killed;
    - SIGTERM/SIGINT, or the lifetime: passed to the child, which gets :data:`STOP_GRACE_S` to
      stop (an FMU that hangs cannot keep it: it is killed then) — so the service always ends.

    The parent also holds a liveliness token (``.../alive/cosim/supervisor``): an agent sees a
    frozen or killed supervisor within the lease, as it sees a frozen child.
    """
    import multiprocessing

    Keys(config.run, config.worker)  # bad input is refused here, with the CLI's message, not in the child
    load_scenario(config.scenario)
    build_config(config.zenoh)
    if config.envs < 1:
        raise CosimError(f"--envs must be >= 1, got {config.envs}")
    context = multiprocessing.get_context("spawn")  # fork would copy Zenoh's threads (DESIGN.md)
    progress = context.RawArray(ctypes.c_int64, watch.HEADER)  # slot (instance), episode, step, heartbeat
    progress[0] = -1
    keys = Keys(config.run, config.worker)
    # The supervisor's own session is opened first and stays up, so the peers learn its locator
    # (gossip) while all is well and a crash report reaches them at once.
    supervisor, child_settings = _supervisor_settings(replace(config.zenoh, role="cosim"))
    with open_session(supervisor) as session:
        token = session.liveliness().declare_token(keys.supervisor_token)  # noqa: F841 (lives with the session)
        child_config = replace(config, zenoh=child_settings)
        child = context.Process(target=_serve_child, args=(child_config, progress, verbosity), name="pomsrl-cosim")
        child.start()
        stop_at: list[float] = []

        def forward(number: int, _frame: FrameType | None) -> None:
            if stop_at:  # passed on once: the rest of a burst (see ServiceLoop._on_signal) is the same request
                return
            stop_at.append(time.monotonic())
            if child.is_alive() and child.pid is not None:
                os.kill(child.pid, number)

        previous = {number: signal.signal(number, forward) for number in (signal.SIGTERM, signal.SIGINT)}
        try:
            trouble = _wait_child(child, progress, config, stop_at, lambda busy: _report_busy(session, keys, busy))
        finally:
            if not stop_at:  # after a signal, the rest of its burst must not reach the CLI's handler (ServiceLoop.run)
                for number, handler in previous.items():
                    signal.signal(number, handler)
        code = child.exitcode if child.exitcode is not None else 1
        if trouble is not None:
            _report(session, config, progress, trouble)
            return 1
        if code < 0 and -code not in (signal.SIGTERM, signal.SIGINT) and not stop_at:
            _report_crash(session, config, progress, signal.Signals(-code).name)
            return 128 - code
    return 0 if stop_at and code in (-signal.SIGKILL, -signal.SIGTERM) else code


WATCH_S = 0.05
"""How often the supervisor looks at its child."""
STOP_GRACE_S = 2.0
"""How long the child gets to stop after SIGTERM/SIGINT or the lifetime before it is killed."""
LIFETIME_SLACK_S = 5.0
"""The child counts its lifetime from when it is up (FMUs loaded); the supervisor allows this much more."""
BUSY_REPORT_S = 0.5
"""An FMI call that has lasted this long is reported (BUSY, naming the instance) to the agent, and
again every BUSY_REPORT_S: well within the agent's reply timeout (2 s), so the agent keeps waiting
for a slow FMU, and learns which one it is, until --step-timeout ends the call."""


def _wait_child(
    child: multiprocessing.process.BaseProcess,
    progress: ctypes.Array[ctypes.c_int64],
    config: CosimServiceConfig,
    stop_at: list[float],
    busy: Callable[[protocol.Busy], None] = lambda report: None,
) -> str | None:
    """Wait for the child to end; kill it when it hangs in an FMU or is stopped (returns why).

    :param busy: called with a BUSY report every BUSY_REPORT_S while one FMI call lasts.
    """
    started = time.monotonic()
    last, since, reported = (progress[0], progress[3]), started, started
    while child.exitcode is None:
        child.join(WATCH_S)
        now = time.monotonic()
        if config.lifetime_s is not None and not stop_at and now - started > config.lifetime_s + LIFETIME_SLACK_S:
            stop_at.append(now)  # the child stops itself at its lifetime; this is the backstop
        if stop_at and now - stop_at[0] > STOP_GRACE_S and child.exitcode is None:
            logger.warning("the cosim child did not stop within %.0f s: killing it", STOP_GRACE_S)
            child.kill()
            child.join()
            return None
        if child.pid is not None and _stopped(child.pid):
            child.kill()
            child.join()
            return f"{protocol.FROZEN_REPORT_PREFIX} (stopped by a signal, e.g. SIGSTOP), so it was killed"
        state = (progress[0], progress[3])
        if state != last or state[0] < 0:
            last, since, reported = state, now, now
        elif now - since <= config.step_timeout_s:
            if now - reported >= BUSY_REPORT_S:
                reported = now
                text = (
                    f"{_instance(config, state[0])} has been in an FMI call for {now - since:.1f} s; "
                    f"the cosim supervisor kills it at --step-timeout {config.step_timeout_s:g} s"
                )
                busy(protocol.Busy(int(progress[1]), int(progress[2]), now - since, config.step_timeout_s, text))
        else:
            child.kill()
            child.join()
            return (
                f"{protocol.CRASH_REPORT_PREFIX}: it was killed because {_instance(config, state[0])} did not "
                f"return from an FMI call within --step-timeout {config.step_timeout_s:g} s (the FMU hangs)"
            )
    return None


def _stopped(pid: int) -> bool:
    """Whether the process is stopped (state T or t in /proc; Linux), i.e. frozen."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[-1].split()[0] in ("T", "t")


def _instance(config: CosimServiceConfig, index: int) -> str:
    names = list(load_scenario(config.scenario).instances.items())
    if 0 <= index < len(names):
        name, instance = names[index]
        return f"instance {name!r} ({instance.fmu.name})"
    return "an FMU"


def _report(
    session: zenoh.Session, config: CosimServiceConfig, progress: ctypes.Array[ctypes.c_int64], text: str
) -> None:
    """Publish an ERROR that tells the agent of the worker why the cosim is gone."""
    episode, step = int(progress[1]), int(progress[2])
    text = f"{text}, during episode {episode} step {step}; restart the cosim to continue"
    logger.error("%s", text)
    keys = Keys(config.run, config.worker)
    session.put(keys.error, protocol.encode(protocol.Error(episode, step, protocol.Source.COSIM, text)))
    time.sleep(CRASH_REPORT_S)  # let it be delivered before the session closes


def _report_busy(session: zenoh.Session, keys: Keys, report: protocol.Busy) -> None:
    """Tell the agent which FMU its pending request waits on (see BUSY_REPORT_S)."""
    logger.warning("episode %d step %d: %s", report.episode, report.step, report.text)
    session.put(keys.error, protocol.encode(report))


def _supervisor_settings(settings: ZenohSettings) -> tuple[ZenohSettings, ZenohSettings]:
    """The supervisor's settings and its child's.

    The supervisor listens on a free port of the child's listen host and connects to the same
    peers; the child connects to it. So the link between the two is up as soon as the child
    is. The supervisor learns the child's peers (the agent) from the child by gossip and opens
    the link to each: it is the only pomsrl process that dials gossiped peers, so the agent
    knows its role (the link is one the agent accepted), and only one side of the pair dials
    (two sides dialling each other at once can end with no link). It subscribes to nothing, so
    a stranger it dials cannot make it do anything. (The supervisor connecting to a child not
    listening yet left the agent without the supervisor's link in about one start in five.)
    """
    host = settings.listen[0].rsplit(":", 1)[0] if settings.listen else LOOPBACK_ANY_PORT.rsplit(":", 1)[0]
    taken = {endpoint.rsplit(":", 1)[1] for endpoint in settings.listen}
    # the child's port is free until the child binds it, so the kernel may offer it again: skip it
    own = next(
        endpoint
        for endpoint in (f"{host}:{free_port(host.split('/', 1)[1])}" for _ in range(100))
        if endpoint.rsplit(":", 1)[1] not in taken
    )
    supervisor = replace(settings, listen=(own,), dials_gossiped_peers=True)
    return supervisor, replace(settings, connect=(*settings.connect, own), dials_gossiped_peers=False)


def _serve_child(config: CosimServiceConfig, progress: ctypes.Array[ctypes.c_int64], verbosity: int) -> None:
    """The child of :func:`supervise`: the real service, dying with its parent, logging as it does."""

    logsetup.configure(verbosity)
    die_with_parent()  # no orphan keeps serving, even while an FMU hangs
    ready = lambda where: print(f"cosim ready: run {config.run} worker {config.worker}; {where}", flush=True)
    code = 0
    try:
        serve(config, ready=ready, progress=progress)
    except PomsrlError as error:
        print(f"pomsrl cosim serve: error: {error}", file=sys.stderr)
        code = 1
    except Exception:  # noqa: BLE001 (a bug: its traceback, then the same exit without finalisation)
        traceback.print_exc()
        code = 1
    # The FMUs are freed and the session closed: leave without the interpreter's finalisation.
    # An FMU's native code can stay mapped after it is freed (pythonfmu's embedded interpreter
    # does), and its destructors then race Zenoh's runtime threads at exit: glibc aborts
    # ("corrupted double-linked list"), and a clean stop would be reported as a crash.
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _report_crash(
    session: zenoh.Session, config: CosimServiceConfig, progress: ctypes.Array[ctypes.c_int64], signal_name: str
) -> None:
    """Publish the ERROR that names the instance the dead child was stepping."""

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
    ready: Callable[[str], None] | None = None,
    progress: ctypes.Array[ctypes.c_int64] | None = None,
) -> None:
    """Run the cosim service until SIGTERM/SIGINT or the lifetime ends.

    :param ready: called once serving, with where the cosim listens (see ServiceLoop.run).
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
            build_config(replace(config.zenoh, role="cosim")), lambda key, payload: service.handle(key, payload)
        )
        service = CosimService(sims, keys, loop, progress)
        loop.subscribe(keys.action)
        token = loop.session.liveliness().declare_token(keys.cosim_token)  # noqa: F841 (lives with the session)
        logger.info("cosim serves %s for run %s worker %s", scenario.name, keys.run, keys.worker)
        supervisor = os.getppid() if progress is not None else None
        loop.run(lifetime_s=config.lifetime_s, ready=ready, tick=lambda: service.check_supervisor(supervisor))
