"""The disturbance study (the paper's Figs. 6 and 7): the same seeded scenario under each
bound eps of the sensor disturbance.

For every eps and seed, one episode of the default scenario runs with the baseline IDM ego
controller, which sees the *measured* signals; the sensor FMU draws the disturbance uniformly
in [-eps, eps] (on distances by default, as in the paper's study). The monitor's safe
distances take the worst case of the same bound (``eps_d``/``eps_v`` of
:class:`monitor.safety.SafeDistanceParams`), so a larger eps means a larger required gap and
a smaller robustness. Robustness is evaluated offline over the recorded measured signals
(equal, float for float, to the online monitor).

Outputs in the study folder: ``fig6_gaps.png``, ``fig7_monitoring.png``, ``table.csv``,
``summary.json`` and ``traces.npz`` (every episode's signals, robustness and safe distances).
"""

from __future__ import annotations

import csv
import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pomsrl.app.experiments.stats import mean_ci

if TYPE_CHECKING:
    from pomsrl.app.experiments.executors import Executor
    from pomsrl.cosim.controller import Controller
    from pomsrl.cosim.master import CoSimulation
    from pomsrl.monitor import DerivedSignal, Formula

logger = logging.getLogger(__name__)

DISTURBED = {"distance": ("eps_d",), "speed": ("eps_v",), "both": ("eps_d", "eps_v")}
"""Which sensor bounds an eps value sets, by the name ``--disturb`` accepts."""


@dataclass(frozen=True)
class DisturbanceConfig:
    """What the study runs; written to ``config.json`` next to its results."""

    eps: tuple[float, ...] = (0.0, 1.0, 5.0, 10.0, 15.0)
    """Disturbance bounds (m for distances, m/s for speeds)."""
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    """Episode seeds (front-car profile, start gaps, sensor noise)."""
    disturb: str = "distance"
    """Sensors that get the disturbance: distance, speed or both."""
    monitor_knows_eps: bool = True
    """Whether the safe distances take the worst case of the disturbance bound."""
    scenario: str = ""
    """Scenario TOML; empty = the default car-following scenario."""
    spec: str = ""
    """pSTL spec or spec name; empty = the paper's formula 16 (the figures reproduce it)."""
    controller: str = "idm"
    """Baseline ego controller (see ``pomsrl simulate --controller``)."""


@dataclass
class EpisodeResult:
    """One (eps, seed) episode."""

    eps: float
    seed: int
    first_violation: float
    """Time of the first rho < 0, or the episode's end time if there is none (censored)."""
    violated: bool
    collided: bool
    error: str | None
    """The FMU failure that ended the episode early, if any (its data up to then is kept)."""
    min_rho: float
    columns: dict[str, np.ndarray] = field(repr=False)


def run_episode(
    sim: CoSimulation,
    controller: Controller,
    formula: Formula,
    derived: Sequence[DerivedSignal],
    dt: float,
    eps: float,
    seed: int,
    disturbed: Sequence[str],
) -> EpisodeResult:
    """One episode at disturbance bound ``eps``; robustness evaluated over its measured signals."""
    from pomsrl.cosim.recording import Recorder
    from pomsrl.cosim.simulate import run_episode as drive
    from pomsrl.monitor import evaluate

    recorder = Recorder(sim.action_names, sim.signal_names, sim.scenario.steps + 1)
    error = drive(sim, controller, seed, recorder, {f"sensor.{name}": eps for name in disturbed})
    columns = {name: np.array(values) for name, values in recorder.as_dict().items()}
    rho = evaluate(formula, columns, dt, derived=derived)
    for signal in derived:
        columns[signal.name] = np.asarray(signal.function(*(columns[n] for n in signal.inputs)), dtype=float)
    columns["rho"] = rho
    violated = np.flatnonzero(rho < 0)
    return EpisodeResult(
        eps=eps,
        seed=seed,
        # an episode without a violation is censored at its end: "no violation within the episode"
        first_violation=float(columns["time"][violated[0] if violated.size else -1]),
        violated=bool(violated.size),
        min_rho=float(rho.min()),
        collided=bool(sim.terminated_by and sim.terminated_by.startswith("collision")),
        error=error,
        columns=columns,
    )


def run_disturbance_study(
    config: DisturbanceConfig,
    out_dir: Path,
    progress: bool = True,
    executor: Executor | None = None,
    report: Callable[[str], None] = print,
) -> list[dict]:
    """Run every (eps, seed) episode, write figures, table and traces; return the table rows.

    Without an executor the episodes run here, one after the other; with one (``--executor
    ray``), each eps is a task. Episodes are deterministic, so both give the same numbers.
    """
    from pomsrl.app.experiments.executors import Task
    from pomsrl.app.experiments.provenance import commit
    from pomsrl.cosim.errors import ScenarioError

    if config.disturb not in DISTURBED:
        raise ScenarioError(f"--disturb {config.disturb!r}: choose one of {', '.join(DISTURBED)}")
    if any(eps < 0 for eps in config.eps):
        raise ScenarioError(f"disturbance bounds must be >= 0, got {list(config.eps)}")
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "config.json").write_text(json.dumps({**asdict(config), "commit": commit()}, indent=2))
    jobs = [(eps, seed) for eps in config.eps for seed in config.seeds]
    if executor is None:
        results = run_episodes(config, jobs, progress)
    else:
        tasks = [
            Task(f"eps {eps:g}", run_episodes, (config, [(eps, seed) for seed in config.seeds], False))
            for eps in config.eps
        ]
        outcomes = executor.run(tasks, report)
        failed = [f"{o.task.name}: {o.error}" for o in outcomes if not o.ok]
        if failed:
            raise ScenarioError("disturbance episodes failed:\n" + "\n".join(failed))
        results = [result for outcome in outcomes for result in outcome.value]
    rows = summarise(results, config)
    _write_table(rows, out_dir / "table.csv")
    (out_dir / "summary.json").write_text(
        json.dumps(
            {"rows": rows, "episodes": [{k: v for k, v in asdict(r).items() if k != "columns"} for r in results]},
            indent=2,
        )
    )
    traces = {f"eps{r.eps:g}_seed{r.seed}_{name}": values for r in results for name, values in r.columns.items()}
    np.savez(out_dir / "traces.npz", **traces)  # type: ignore[arg-type]  # numpy's stub matches **arrays against allow_pickle: bool
    plot_seed = config.seeds[0]
    shown = [r for r in results if r.seed == plot_seed]
    plot_gaps(shown, out_dir / "fig6_gaps.png")
    plot_monitoring(shown, out_dir / "fig7_monitoring.png")
    return rows


def run_episodes(config: DisturbanceConfig, jobs: Sequence[tuple[float, int]], progress: bool) -> list[EpisodeResult]:
    """The episodes of ``jobs`` ((eps, seed) pairs), in one co-simulation (one task of the study)."""
    from tqdm import tqdm

    from pomsrl.carfollowing.controllers import make_controller
    from pomsrl.carfollowing.defaults import DEFAULT_SCENARIO, PAPER_SPEC, resolve_spec
    from pomsrl.carfollowing.safety import SafeDistanceParams, safe_distance_signals
    from pomsrl.cosim.master import CoSimulation
    from pomsrl.cosim.scenario import load_scenario
    from pomsrl.monitor import parse

    scenario = load_scenario(config.scenario or DEFAULT_SCENARIO)
    formula = parse(resolve_spec(config.spec).text if config.spec else PAPER_SPEC)
    controller = make_controller(config.controller, tuple(scenario.signals), scenario.actions)
    disturbed = DISTURBED[config.disturb]
    results: list[EpisodeResult] = []
    with CoSimulation(scenario) as sim:
        for eps, seed in tqdm(jobs, desc="disturbance study", disable=not progress, unit="episode"):
            bounds = {name: eps for name in disturbed} if config.monitor_knows_eps else {}
            derived = safe_distance_signals(SafeDistanceParams.from_scenario(scenario, bounds))
            results.append(run_episode(sim, controller, formula, derived, scenario.dt, eps, seed, disturbed))
    return results


def summarise(results: Sequence[EpisodeResult], config: DisturbanceConfig) -> list[dict]:
    """One row per eps: first violation time (censored at the episode end) and min robustness
    over the seeds, with CIs."""
    rows = []
    for eps in config.eps:
        group = [r for r in results if r.eps == eps]
        first = [r.first_violation for r in group]
        violated = sum(r.violated for r in group)
        rows.append(
            {
                "eps": eps,
                "episodes": len(group),
                "violating_episodes": int(violated),
                "first_violation_s": str(mean_ci(first)),
                "first_violation_mean_s": mean_ci(first).mean,
                "min_rho": str(mean_ci([r.min_rho for r in group])),
                "min_rho_mean": mean_ci([r.min_rho for r in group]).mean,
                "collisions": sum(r.collided for r in group),
                "fmu_failures": sum(r.error is not None for r in group),
            }
        )
    return rows


def _write_table(rows: Sequence[dict], path: Path) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def plot_gaps(results: Sequence[EpisodeResult], path: Path) -> None:
    """Fig. 6: actual and measured gaps with the minimum safe distances, one row per eps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(len(results), 2, sharex=True, figsize=(11, 2.2 * len(results)), squeeze=False)
    for row, result in zip(axes, results):
        c = result.columns
        for ax, side in zip(row, ("f", "b")):
            ax.plot(c["time"], c[f"d_{side}_true"], color="black", label=f"actual d_{side}")
            ax.plot(c["time"], c[f"d_{side}"], color="tab:blue", alpha=0.6, linewidth=0.8, label=f"measured d_{side}")
            ax.plot(c["time"], c[f"d_{side}_safe"], "--", color="tab:red", label=f"d_{side}_safe")
            ax.set_ylabel(f"eps={result.eps:g}\n[m]")
            ax.grid(True, alpha=0.3)
    axes[0][0].set_title("front: gap and minimum safe distance")
    axes[0][1].set_title("rear: gap and minimum safe distance")
    axes[0][0].legend(fontsize="small")
    axes[0][1].legend(fontsize="small")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    figure.suptitle(f"seed {results[0].seed}: gaps and safe distances under sensor disturbance")
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def plot_monitoring(results: Sequence[EpisodeResult], path: Path) -> None:
    """Fig. 7: (a) Boolean satisfaction and (b) robustness over time, one line per eps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (boolean, robustness) = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    for index, result in enumerate(results):
        c = result.columns
        boolean.step(c["time"], (c["rho"] >= 0).astype(float) + 1.5 * index, where="post", label=f"eps={result.eps:g}")
        robustness.plot(c["time"], c["rho"], label=f"eps={result.eps:g}")
    boolean.set_yticks([1.5 * i + 0.5 for i in range(len(results))], [f"eps={r.eps:g}" for r in results])
    boolean.set_title("(a) Boolean satisfaction (high = satisfied)")
    robustness.axhline(0.0, color="black", linewidth=0.8)
    robustness.set_title("(b) robustness rho")
    robustness.set_ylabel("rho [m]")
    robustness.set_xlabel("time [s]")
    robustness.legend(fontsize="small")
    for ax in (boolean, robustness):
        ax.grid(True, alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
