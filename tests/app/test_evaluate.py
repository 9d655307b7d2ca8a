"""``pomsrl evaluate``: what its figure shows, and how fast a wrong run folder is refused."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


def test_evaluation_figure_draws_the_baselines_beside_the_policy_on_named_action_axes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from pomsrl.agents import plots
    from pomsrl.app.cli import main

    figures = []
    build = plots.trajectory_figure

    def keep(*args, **kwargs):
        figures.append(build(*args, **kwargs))
        return figures[-1]

    monkeypatch.setattr(plots, "trajectory_figure", keep)
    assert main(["evaluate", "pom-sddpg", "--episodes", "1", "--baseline", "idm", "--out", str(tmp_path)]) == 0
    (figure,) = figures
    assert [axis.get_ylabel() for axis in figure.axes] == ["reward", "rho", "acceleration [m/s2]", "steering [rad]"]
    legend = [text.get_text() for text in figure.axes[0].get_legend().get_texts()]
    assert legend == ["pom-sddpg (best policy)", "baseline idm"]
    for axis in figure.axes:  # one line per series and episode in every panel (and rho's zero line)
        assert len([line for line in axis.get_lines() if len(line.get_xdata()) > 2]) == 2
    steering = figure.axes[3].get_lines()[0].get_ydata()
    assert max(abs(steering)) <= 0.005  # the scenario's steering range in rad, not the normalised [-1, 1]
    assert (tmp_path / "evaluation.png").stat().st_size > 10_000


def test_a_missing_run_folder_is_refused_in_one_line_before_torch_loads(tmp_path: Path) -> None:
    missing = tmp_path / "nonexistent"
    code = (
        "import sys\n"
        "from pomsrl.app.cli import main\n"
        f"status = main(['evaluate', {str(missing)!r}])\n"
        "print('torch' in sys.modules)\n"
        "sys.exit(status)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 1 and done.stdout.strip() == "False"
    assert done.stderr.strip() == (
        f"pomsrl evaluate: error: policy {str(missing)!r}: no such run folder (looked for {missing}) "
        "and no shipped policy of that name (shipped: pom-sddpg)"
    )


def test_baselines_alone_are_scored_without_loading_torch(tmp_path: Path) -> None:
    # torch's imports are most of a short evaluation's time (~1.8 s of ~4 s): a config, the
    # environments and the controllers need none of it, only a trained policy does
    code = (
        "import sys\n"
        "from pomsrl.app.cli import main\n"
        f"status = main(['evaluate', '--baseline', 'idm', '--episodes', '1', '--out', {str(tmp_path)!r}])\n"
        "print('torch' in sys.modules)\n"
        "sys.exit(status)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "False"
    assert json.loads((tmp_path / "evaluation.json").read_text())["baseline_idm"]["episodes"] == 1


def _evaluation(tmp_path: Path, name: str, *extra: str) -> dict:
    from pomsrl.app.cli import main

    out = tmp_path / name
    argv = ["evaluate", "--scenario", "close_brake", "--baseline", "idm", "--episodes", "1", "--clauses"]
    assert main([*argv, *extra, "--out", str(out)]) == 0
    return json.loads((out / "evaluation.json").read_text())


def test_spec_changes_what_the_monitor_says_and_nothing_the_controller_does(tmp_path: Path) -> None:
    from pomsrl.carfollowing.defaults import DEFAULT_SPEC

    own = _evaluation(tmp_path, "own")
    default_by_text = _evaluation(tmp_path, "text", "--spec", DEFAULT_SPEC)
    paper = _evaluation(tmp_path, "paper", "--spec", "paper")
    assert default_by_text["baseline_idm"] == own["baseline_idm"]
    assert default_by_text["clauses"] == own["clauses"]
    assert paper["spec"] == "paper"
    assert paper["baseline_idm"]["return_mean"] == own["baseline_idm"]["return_mean"]
    assert paper["baseline_idm"]["rho_mean"] != own["baseline_idm"]["rho_mean"]  # metres, not scaled margins
    assert len(own["clauses"]["baseline idm"]["clauses"]) == 4  # two gaps and the lane's two sides
    assert [c["clause"] for c in paper["clauses"]["baseline idm"]["clauses"]] == [
        "(d_f > d_f_safe)",
        "once[0.0, 2.0] d_b > d_b_safe",
    ]


def _refused(tmp_path: Path, *arguments: str) -> str:
    """``pomsrl evaluate ARGUMENTS`` in ``tmp_path``, which must fail; its stderr."""
    command = [sys.executable, "-m", "pomsrl", "evaluate", *arguments]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode != 0
    return done.stderr


def test_a_malformed_spec_is_refused_with_its_caret_before_anything_starts(tmp_path: Path) -> None:
    stderr = _refused(tmp_path, "--baseline", "idm", "--spec", "historically[0, 2](d_f >)")
    assert "^" in stderr and "d_f >" in stderr, stderr
    assert not (tmp_path / "runs").exists()  # nothing written


def test_spec_is_refused_for_a_task_which_names_its_own(tmp_path: Path) -> None:
    stderr = _refused(tmp_path, "--baseline", "idm", "--task", "cartpole", "--spec", "paper")
    assert "[spec] table" in stderr, stderr
