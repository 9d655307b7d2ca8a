"""The action columns of a recorded trajectory: row k holds the action applied from t_k to t_k+1.

The oracle is the controller itself: it logs the sample it was shown and the action it
returned, and the trajectory must pair them in the same row; the final row, where no step
follows, repeats the last applied action.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from pomsrl.app.cli import main
from pomsrl.carfollowing import DEFAULT_SCENARIO
from pomsrl.cosim.recording import load_trajectory
from pomsrl.cosim.scenario import load_scenario
from pomsrl.cosim.simulate import simulate


class LoggingController:
    """A different acceleration and steering every step, with what it saw and returned."""

    required_signals: tuple[str, ...] = ()

    def __init__(self) -> None:
        self.log: list[tuple[float, float, float]] = []
        """(measured gap d_f it was shown, acceleration, steering) per call."""

    def act(self, signals: Mapping[str, float]) -> dict[str, float]:
        k = len(self.log)
        action = {"acceleration": -2.0 + 0.01 * k, "steering": 1e-4 * np.sin(k / 5.0)}
        self.log.append((signals["d_f"], action["acceleration"], action["steering"]))
        return action


def test_row_k_holds_the_action_the_controller_chose_from_row_k(tmp_path: Path) -> None:
    controller = LoggingController()
    result = simulate(load_scenario(DEFAULT_SCENARIO), controller, "logging", seed=2, out_dir=tmp_path / "run")
    trajectory = load_trajectory(tmp_path / "run" / "trajectory.csv")
    log = np.array(controller.log)
    steps = len(log)
    assert result.error is None and steps == result.steps and len(trajectory["time"]) == steps + 1
    np.testing.assert_array_equal(trajectory["d_f"][:steps], log[:, 0])  # the row it was shown...
    np.testing.assert_array_equal(trajectory["acceleration"][:steps], log[:, 1])  # ...holds what it chose
    np.testing.assert_array_equal(trajectory["steering"][:steps], log[:, 2])
    assert trajectory["acceleration"][-1] == log[-1, 1] and trajectory["steering"][-1] == log[-1, 2]


def test_simulate_writes_only_finite_columns_and_spec_eval_reads_an_action(tmp_path: Path, capsys) -> None:
    run = tmp_path / "run"
    assert main(["simulate", "--controller", "constant", "--seed", "1", "--out", str(run)]) == 0
    trajectory = load_trajectory(run / "trajectory.csv")
    for name, column in trajectory.items():
        assert np.isfinite(column).all(), f"{name} has non-finite values at rows {np.flatnonzero(~np.isfinite(column))}"
    assert (trajectory["acceleration"] == 0.0).all()  # the constant controller coasts
    capsys.readouterr()
    assert main(["spec", "eval", "historically(acceleration < 0.5)", str(run / "trajectory.csv")]) == 0
    assert "satisfied:  100.0 % of samples" in capsys.readouterr().out
