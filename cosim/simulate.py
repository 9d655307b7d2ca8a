"""One episode of a scenario under a controller, written to a run folder.

This is what ``pomsrl simulate`` runs: it exercises the whole co-simulation loop (FMUs,
connections, signals, termination, recording) before any learning exists. A run folder
holds ``config.toml`` (the resolved scenario, seed, controller and start values: enough to
reproduce it), ``trajectory.csv``/``.npz``, a plot (every signal over time, unless the caller
passes a plot of its own) and ``summary.json``.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import tomli_w

from pomsrl.cosim.controller import Controller
from pomsrl.cosim.errors import FMUStepError
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.plots import plot_signals
from pomsrl.cosim.recording import Recorder
from pomsrl.cosim.scenario import Scenario, StartValue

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
    """
    nan_action = [math.nan] * len(sim.action_names)
    try:
        signals = sim.reset(seed, overrides)
        recorder.append(sim.time, nan_action, signals)
        for _ in range(sim.scenario.steps):
            wanted = controller.act(sim.signal_dict())
            action = [wanted.get(name, 0.0) for name in sim.action_names]
            signals = sim.step(action)
            recorder.append(sim.time, action, signals)
            if sim.terminated_by:
                logger.info("episode terminated by %s at t=%g s", sim.terminated_by, sim.time)
                break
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
    (out_dir / "summary.json").write_text(json.dumps(asdict(result), indent=2))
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
