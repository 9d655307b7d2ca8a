"""One episode of a scenario under a controller, written to a run folder.

This is what ``pomsrl simulate`` runs: it exercises the whole co-simulation loop (FMUs,
connections, signals, termination, recording) before any learning exists. A run folder
holds ``config.toml`` (the resolved scenario, seed, controller and start values: enough to
reproduce it), ``trajectory.csv``/``.npz``, a plot (every signal over time, unless the caller
passes a plot of its own) and ``summary.json``.
"""

from __future__ import annotations

import errno
import json
import logging
import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import tomli_w

from pomsrl.cosim.controller import Controller
from pomsrl.cosim.errors import CosimError, FMUStepError, ScenarioError
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.plots import plot_signals
from pomsrl.cosim.recording import Recorder
from pomsrl.cosim.scenario import Scenario, StartValue, scenario_from_dict

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SimulationResult:
    """What a run reached; ``error`` is set when an FMU failed (the data up to then is saved)."""

    out_dir: str
    steps: int
    end_time: float
    plot: str
    terminated_by: str | None
    error: str | None
    min_signals: dict[str, float]


def run_episode(
    sim: CoSimulation,
    controller: Controller,
    seed: int,
    recorder: Recorder,
    overrides: Mapping[str, StartValue] | None = None,
) -> str | None:
    """Drive one episode with ``controller`` into ``recorder``; returns the FMU error, if any.

    The episode ends at the stop time, at a termination condition, or when an FMU fails; the
    rows reached so far stay in the recorder either way.

    Row k holds the signals at t_k and the action applied over the step that starts there (from
    t_k to t_k+1), so every column is finite and a spec over an action reads the action its
    signals led to. The final row, where no step follows, repeats the last applied action. A
    row is recorded before its step is taken, so when that step fails the row keeps the action
    that was being applied.
    """
    try:
        signals = sim.reset(seed, overrides)
        action: list[float] = []  # a scenario has at least one step (scenario_from_dict checks)
        for _ in range(sim.scenario.steps):
            wanted = controller.act(sim.signal_dict())
            action = [wanted.get(name, 0.0) for name in sim.action_names]
            recorder.append(sim.time, action, signals)
            signals = sim.step(action)
            if sim.terminated_by:
                logger.info("episode terminated by %s at t=%g s", sim.terminated_by, sim.time)
                break
        recorder.append(sim.time, action, signals)
    except FMUStepError as failure:
        logger.error("%s", failure)
        return str(failure)
    return None


SPILL = ".trajectory.npy"
"""The memory-mapped recording of a running simulation (see :func:`simulate`)."""

Plot = Callable[[Mapping[str, np.ndarray], Path, str], Path]
"""Draws a recorded trajectory (columns by name) into a file and returns its path."""


def simulate(
    scenario: Scenario,
    controller: Controller,
    controller_name: str,
    *,
    seed: int,
    out_dir: Path,
    plot: Plot | None = None,
    spill: bool = False,
) -> SimulationResult:
    """Run one episode (until stop time, a termination condition, or an FMU failure).

    :param plot: draws the trajectory; default :func:`~pomsrl.cosim.plots.plot_signals` into
        ``signals.png``.
    :param spill: record into ``out_dir/SPILL`` (memory-mapped) as the episode goes, so that a
        supervisor can write the trajectory out if an FMU kills or hangs this process
        (:func:`~pomsrl.cosim.recording.recover`); removed at a normal end.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    logger.info(
        "simulating %s under the %s controller, seed %d, into %s", scenario.name, controller_name, seed, out_dir
    )
    try:
        return _simulate(scenario, controller, controller_name, seed, out_dir, plot, spill)
    except OSError as error:
        if error.errno not in _FULL:
            raise
        kept = sorted(path.name for path in out_dir.iterdir() if path.is_file() and path.stat().st_size)
        raise CosimError(
            f"cannot write {error.filename or out_dir}: {error.strerror} (the disk is full or a file size limit is "
            f"reached); kept what was written so far in {out_dir}: {', '.join(kept) or 'nothing'}"
        ) from None


_FULL = (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)


def _simulate(
    scenario: Scenario,
    controller: Controller,
    controller_name: str,
    seed: int,
    out_dir: Path,
    plot: Plot | None,
    spill: bool,
) -> SimulationResult:
    with CoSimulation(scenario) as sim:
        start_values = sim.start_values(seed)
        _write_config(out_dir / "config.toml", scenario, controller_name, seed, start_values)
        recorder = Recorder(sim.action_names, sim.signal_names, scenario.steps + 1, out_dir / SPILL if spill else None)
        error = run_episode(sim, controller, seed, recorder)
        terminated_by = sim.terminated_by
    recorder.save(out_dir)
    recorder.discard_spill()
    columns = recorder.as_dict()
    title = f"{scenario.name}, seed {seed}, {controller_name}"
    if plot is None:
        figure = plot_signals(columns, list(scenario.signals), out_dir / "signals.png", title)
    else:
        figure = plot(columns, out_dir, title)
    result = SimulationResult(
        out_dir=str(out_dir),
        steps=len(recorder) - 1,
        end_time=float(columns["time"][-1]) if len(recorder) else 0.0,
        plot=figure.name,
        terminated_by=terminated_by,
        error=error,
        min_signals={name: float(min(columns[name], default=math.nan)) for name in scenario.signals},
    )
    with (out_dir / "summary.json").open("w") as handle:
        handle.write(json.dumps(asdict(result), indent=2))
    return result


def _write_config(path: Path, scenario: Scenario, controller: str, seed: int, start_values: dict) -> None:
    resolved = {
        "scenario_file": str(scenario.path) if scenario.path else "",
        "seed": seed,
        "controller": controller,
        "start_values": start_values,
        "scenario": dict(scenario.raw),
    }
    path.write_text(tomli_w.dumps(resolved))


def load_run_scenario(run_dir: Path) -> Scenario | None:
    """The scenario of a run folder :func:`simulate` wrote, with the start values of its episode.

    A trace's facts (braking limits, sensor bounds) are those of the run that recorded it, not
    of whatever the scenario file says now: ``config.toml`` keeps a copy of the scenario and
    the start values the episode used, random ones as drawn, so the result has those as its
    parameters and nothing left to randomise. It is for reading those facts: FMU locations
    resolve against the recorded scenario file's folder, where an SSP system's FMUs are not.
    None when the folder has no config.toml of a simulate run (a training run's has no scenario).
    """
    path = run_dir / "config.toml"
    if not path.is_file():
        return None
    try:
        config = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"{path}: malformed TOML: {error}") from None
    raw, start_values = config.get("scenario"), config.get("start_values", {})
    if not isinstance(raw, dict) or not isinstance(start_values, dict):
        return None
    source = Path(config["scenario_file"]) if config.get("scenario_file") else None
    scenario = scenario_from_dict(
        raw, base_dir=source.parent if source else run_dir, name=source.stem if source else run_dir.name, path=source
    )
    instances = {
        name: replace(instance, parameters={**instance.parameters, **start_values.get(name, {})})
        for name, instance in scenario.instances.items()
    }
    return replace(scenario, instances=instances, randomize=())
