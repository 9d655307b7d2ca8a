"""``spec eval --safe-distances`` on a trace of a run folder takes that run's limits, and says so.

A scenario that brakes differently from the default (ego 5 m/s2, front car 9 m/s2) and draws
its distance-sensor bound per episode is simulated by the real ``pomsrl simulate``; the oracle
is the monitor evaluated with those limits typed in here (the drawn bound read from the run's
config.toml), and it differs from the default limits on the same trace.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from pomsrl import monitor
from pomsrl.app.cli import main
from pomsrl.carfollowing import DEFAULT_SCENARIO
from pomsrl.carfollowing.defaults import PAPER_SPEC
from pomsrl.carfollowing.safety import SafeDistanceParams, safe_distance_signals
from pomsrl.cosim.recording import load_trajectory


def _braking_variant(folder: Path) -> Path:
    text = DEFAULT_SCENARIO.read_text()
    for old, new in (
        ("rear_overhang = 0.9, a_max = 8.0", "rear_overhang = 0.9, a_max = 5.0"),  # ego
        ("t_brake_max = 22.0, a_max = 8.0", "t_brake_max = 22.0, a_max = 9.0"),  # front car
    ):
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = folder / "hard_braking.toml"
    path.write_text(text + '"sensor.eps_d" = [0.2, 0.6]\n')  # appended to [randomize], the last table
    return path


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run folder of the variant; its scenario file is gone, as after an edit or a move."""
    folder = tmp_path_factory.mktemp("limits")
    scenario = _braking_variant(folder)
    assert main(["simulate", str(scenario), "--seed", "3", "--out", str(folder / "run")]) == 0
    scenario.unlink()
    return folder / "run"


def _evaluate(trace: Path, out: Path, *options: str) -> np.ndarray:
    assert (
        main(["spec", "eval", PAPER_SPEC, str(trace), "--safe-distances", "derived", "--out", str(out), *options]) == 0
    )
    return np.loadtxt(out, delimiter=",", skiprows=1)[:, 1]


def _oracle(trace: Path, params: SafeDistanceParams) -> np.ndarray:
    return monitor.evaluate(PAPER_SPEC, load_trajectory(trace), 0.1, derived=safe_distance_signals(params))


def test_a_trace_of_a_run_folder_is_evaluated_with_that_runs_limits(run, tmp_path, capsys):
    eps_d = tomllib.loads((run / "config.toml").read_text())["start_values"]["sensor"]["eps_d"]
    assert 0.2 <= eps_d <= 0.6
    own = SafeDistanceParams(b_ego_min=5.0, b_ego_max=5.0, b_front_max=9.0, b_rear_min=8.0, eps_d=eps_d)
    trace = run / "trajectory.csv"
    expected = _oracle(trace, own)
    assert not np.array_equal(expected, _oracle(trace, SafeDistanceParams.uniform(8.0)))  # the limits matter here
    capsys.readouterr()
    assert np.array_equal(_evaluate(trace, tmp_path / "rho.csv"), expected)
    out = capsys.readouterr().out
    limits = next(line for line in out.splitlines() if line.startswith("limits:"))
    assert f"the run in {run} (config.toml: scenario {run.parent / 'hard_braking.toml'})" in limits
    assert "b_ego_min = 5, b_ego_max = 5, b_front_max = 9, b_rear_min = 8" in limits
    assert f"eps_d = {eps_d:.10g}" in limits


def test_an_explicit_scenario_wins_over_the_runs_own(run, tmp_path, capsys):
    trace = run / "trajectory.npz"
    rho = _evaluate(trace, tmp_path / "rho.csv", "--scenario", "car_following")
    assert np.array_equal(rho, _oracle(trace, SafeDistanceParams.uniform(8.0)))
    assert f"limits of --scenario {DEFAULT_SCENARIO}: b_ego_min = 8," in capsys.readouterr().out


def test_a_trace_outside_a_run_folder_names_the_default_limits(run, tmp_path, capsys):
    trace = tmp_path / "copied.npz"
    trace.write_bytes((run / "trajectory.npz").read_bytes())
    rho = _evaluate(trace, tmp_path / "rho.csv")
    assert np.array_equal(rho, _oracle(trace, SafeDistanceParams.uniform(8.0)))
    assert f"limits of the default scenario {DEFAULT_SCENARIO}: b_ego_min = 8," in capsys.readouterr().out
