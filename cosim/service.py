"""The co-simulation process: ``pomsrl cosim serve SCENARIO``.

It serves one (run, worker): RESET and ACTION requests arrive on ``pomsrl/<run>/<worker>/action``;
each is answered with an EPISODE_START or STEP on ``.../signals`` carrying the same (episode,
step), which the monitor and the agent both receive. A request that does not fit (bad bytes,
another episode, a step out of order, the wrong number of actions) is dropped and answered with
an ERROR on ``.../error``; an FMU failure ends the episode with a FAILED step naming the
instance. The process announces itself with a liveliness token on ``.../alive/cosim``.
"""

from __future__ import annotations

import faulthandler
import json
import logging
import sys
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field

import numpy as np

from cosim.errors import CosimError, FMUStepError
from cosim.master import CoSimulation
from cosim.scenario import load_scenario
from pomsrl.transport import protocol
from pomsrl.transport.errors import ProtocolError
from pomsrl.transport.keys import Keys
from pomsrl.transport.service import ServiceLoop, error_reply
from pomsrl.transport.session import ZenohSettings, open_session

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

    def __init__(self, sims: list[CoSimulation], keys: Keys, loop: ServiceLoop) -> None:
        self.sims, self.sim, self.keys, self.loop = sims, sims[0], keys, loop
        self.episode: int | None = None
        self.running = False
        self.batch = _Batch(sims)
        self._signals = loop.publisher(keys.signals)
        self._errors = loop.publisher(keys.error)

    def handle(self, key: str, payload: bytes) -> None:
        """Handle one request; bad ones are logged, dropped and answered with an ERROR."""
        try:
            message = protocol.decode(payload)
            if isinstance(message, protocol.Reset):
                reply = self._reset(message)
            elif isinstance(message, protocol.Action):
                reply = self._step(message)
            elif isinstance(message, protocol.BatchReset):
                reply = self.batch.reset(message)
            elif isinstance(message, protocol.BatchAction):
                reply = self.batch.step(message)
            else:
                raise ProtocolError(f"{type(message).__name__} is not a request the cosim takes "
                                    "(it takes RESET, ACTION, BATCH_RESET and BATCH_ACTION)")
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
        self.running = False
        signals = self.sim.reset(message.seed, message.overrides)
        self.episode, self.running = message.episode, True
        logger.info("episode %d (seed %s) started", message.episode, message.seed)
        return protocol.EpisodeStart(message.episode, self.sim.time, signals, self.sim.signal_names,
                                     self.sim.dt, self.sim.scenario.steps)

    def _step(self, message: protocol.Action) -> protocol.StepResult:
        expected = self.sim.step_index + 1
        if not self.running or message.episode != self.episode:
            state = f"episode {self.episode} is running" if self.running else "no episode is running"
            raise ProtocolError(f"action for episode {message.episode} step {message.step}, but {state}: "
                                "send RESET first")
        if message.step != expected:
            raise ProtocolError(f"action for step {message.step} out of order: episode {self.episode} "
                                f"expects step {expected}")
        if len(message.values) != len(self.sim.action_names):
            raise ProtocolError(f"{len(message.values)} action values, the scenario has "
                                f"{len(self.sim.action_names)} ({', '.join(self.sim.action_names)})")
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
        elif self.sim.step_index >= self.sim.scenario.steps:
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
            raise ProtocolError(f"BATCH_RESET with {len(message.seeds)} seeds, this worker has {len(self.sims)} "
                                "environments (pomsrl cosim serve --envs)")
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
            raise ProtocolError(f"batch action for episode {message.episode}, but the batch runs episode "
                                f"{self.episode}: send BATCH_RESET first")
        if message.step != self.step_index + 1:
            raise ProtocolError(f"batch action for step {message.step} out of order: expected step {self.step_index + 1}")
        expected = (len(self.sims), len(self.sims[0].action_names))
        if message.actions.shape != expected:
            raise ProtocolError(f"batch actions of shape {message.actions.shape}, this worker takes {expected}")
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
            elif sim.step_index >= sim.scenario.steps:
                self.status[i] = protocol.Status.TRUNCATED
        self.step_index = message.step
        return protocol.BatchStep(message.episode, message.step, self.status.copy(), self.signals.copy())


def serve(config: CosimServiceConfig, ready: Callable[[], None] | None = None) -> None:
    """Run the cosim service until SIGTERM/SIGINT or the lifetime ends."""
    keys = Keys(config.run, config.worker)
    if not faulthandler.is_enabled():  # an FMU that segfaults leaves the Python stack of the step in the log
        faulthandler.enable(sys.__stderr__)
    scenario = load_scenario(config.scenario)
    if config.envs < 1:
        raise CosimError(f"--envs must be >= 1, got {config.envs}")
    with ExitStack() as stack:
        sims = [stack.enter_context(CoSimulation(scenario)) for _ in range(config.envs)]
        loop = ServiceLoop(open_session(config.zenoh), lambda key, payload: service.handle(key, payload))
        service = CosimService(sims, keys, loop)
        loop.subscribe(keys.action)
        token = loop.session.liveliness().declare_token(keys.cosim_token)  # noqa: F841 (lives with the session)
        logger.info("cosim serves %s for run %s worker %s", scenario.name, keys.run, keys.worker)
        loop.run(lifetime_s=config.lifetime_s, ready=ready)
