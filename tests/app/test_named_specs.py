"""Named specs (``default``, ``paper``) are taken wherever a formula is: spec check/eval, monitor serve.

The oracle is the named spec's own formula text (:data:`pomsrl.carfollowing.defaults.SPECS`) with
the case study's safe distances at the default scenario's limits (every car brakes at 8 m/s2).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pomsrl import monitor
from pomsrl.app.cli import build_parser, main
from pomsrl.carfollowing.defaults import SPECS
from pomsrl.carfollowing.env import CarFollowingConfig
from pomsrl.carfollowing.safety import SafeDistanceParams, safe_distance_signals
from pomsrl.monitor.printer import tree


def test_monitor_serve_with_its_defaults_reaches_ready_and_exits_0():
    # the documented `pomsrl monitor serve --listen ...`, here on a free loopback port (the default)
    result = subprocess.run(
        [sys.executable, "-m", "pomsrl", "monitor", "serve", "--lifetime", "2"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[0].startswith("monitor ready"), result.stdout  # what launch.start waits for


@pytest.mark.parametrize("name", sorted(SPECS))
def test_spec_check_of_a_named_spec_prints_its_formulas_ast_and_safe_distances(name, capsys):
    assert main(["spec", "check", name, "--dt", "0.1"]) == 0
    out = capsys.readouterr().out
    formula = monitor.parse(SPECS[name])
    assert f"formula:  {formula}\n" in out
    assert "ast:\n" + tree(formula.root, indent="  ") + "\n" in out
    assert "horizon:  4 s = 40 steps" in out
    assert "derived:  d_f_safe:" in out and "derived:  d_b_safe:" in out


@pytest.fixture
def trace(tmp_path) -> tuple[Path, dict[str, np.ndarray]]:
    """A car-following trace (as .npz) outside any run folder, and its columns."""
    t = np.arange(80) * 0.1
    columns = {
        "time": t,
        "v": 12 + np.sin(t),
        "v_f": 11 + np.cos(t),
        "v_b": 12 + 0 * t,
        "d_f": 40 - 3 * t,
        "d_b": 25 + t,
        "lat_offset": 0.9 * np.sin(t / 2),
    }
    np.savez(tmp_path / "trace.npz", **columns)
    return tmp_path / "trace.npz", columns


def _rho(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", skiprows=1)[:, 1]


def test_spec_eval_of_a_named_spec_equals_its_formula_with_the_safe_distances(trace, tmp_path):
    path, columns = trace
    assert main(["spec", "eval", "default", str(path), "--out", str(tmp_path / "rho.csv")]) == 0
    derived = safe_distance_signals(SafeDistanceParams.uniform(8.0))
    expected = monitor.evaluate(SPECS["default"], columns, 0.1, derived=derived)
    assert np.array_equal(_rho(tmp_path / "rho.csv"), expected)
    assert (expected < 0).any() and (expected >= 0).any()  # the trace exercises both outcomes


def test_safe_distances_none_lets_a_named_spec_read_distances_given_as_expressions(trace, tmp_path):
    path, columns = trace
    own = ["d_f_safe = 1.0*v + v^2/16", "d_b_safe = 5 + 0*v_b"]
    options = [item for text in own for item in ("--derived", text)] + ["--safe-distances", "none"]
    assert main(["spec", "eval", "paper", str(path), *options, "--out", str(tmp_path / "rho.csv")]) == 0
    derived = [monitor.expression_signal(text) for text in own]
    assert np.array_equal(_rho(tmp_path / "rho.csv"), monitor.evaluate(SPECS["paper"], columns, 0.1, derived=derived))


def test_spec_export_fmu_of_a_named_spec_builds_its_formula_with_the_safe_distances(tmp_path, capsys):
    assert main(["spec", "export-fmu", "paper", "--dt", "0.1", "--out", str(tmp_path / "M.fmu"), "--fmi", "2"]) == 0
    out = capsys.readouterr().out
    assert f"formula:    {monitor.parse(SPECS['paper'])}\n" in out
    assert "inputs:     d_b, d_f, v, v_b, v_f\n" in out  # the safe distances' inputs, computed inside
    assert "b_ego_min = 8" in out and (tmp_path / "M.fmu").stat().st_size > 0


@pytest.mark.parametrize("command", [["spec", "check", "defualt"], ["monitor", "serve", "--spec", "defualt"]])
def test_a_spec_that_is_neither_a_name_nor_a_formula_names_the_known_specs(command, capsys):
    assert main([*command, "--lifetime", "1"] if command[0] == "monitor" else command) == 1
    err = capsys.readouterr().err
    assert "did you mean the named spec 'default'? (named specs: default, unscaled, paper)" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("spelling", ["--safe-distances", "--safe-distance"])
@pytest.mark.parametrize("command", [["monitor", "serve"], ["spec", "eval", "default", "trace.csv"]])
def test_safe_distances_option_has_one_name_and_the_old_spelling_as_alias(command, spelling):
    args = build_parser().parse_args([*command, spelling, "paper"])
    assert args.safe_distances == "paper"


def test_the_environments_monitor_command_line_parses_with_its_settings():
    config = CarFollowingConfig(spec="paper", safe_distance="paper")
    args = build_parser().parse_args(config.monitor_arguments())
    assert (args.spec, args.safe_distances) == (SPECS["paper"], "paper")
