"""Files that are not what a command expects: refused in one line, or named for what they are."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from tiny_run import tiny_config

from pomsrl.app.cli import main

TINY = tiny_config(
    total_steps=300, learning_starts=100, n_envs=1, eval_episodes=1, checkpoint_every=300, progress=False
)


def test_a_named_pipe_given_as_scenario_is_named_for_what_it_is(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    fifo = tmp_path / "scenario.toml"
    os.mkfifo(fifo)
    assert main(["simulate", str(fifo), "--step-timeout", "0"]) == 1  # refused without opening it (no hang)
    assert "it is a named pipe (FIFO), not a regular file" in capsys.readouterr().err


def test_spec_eval_out_to_a_device_is_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    trace = tmp_path / "trace.csv"
    trace.write_text("time,a\n0.0,1.0\n0.1,2.0\n")
    assert main(["spec", "eval", "a > 0", str(trace), "--out", "/dev/null"]) == 1
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "not a regular file" in error[0]


def test_evaluate_says_it_scores_the_last_checkpoint_when_best_pt_is_gone(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    config, run = tmp_path / "tiny.toml", tmp_path / "run"
    config.write_text(TINY)
    assert main(["train", "--config", str(config), "--out", str(run), "--step-timeout", "0"]) == 0
    (run / "best.pt").unlink()
    capsys.readouterr()
    assert main(["evaluate", str(run), "--episodes", "1", "--out", str(tmp_path / "ev")]) == 0
    out = capsys.readouterr().out
    assert f"{run} has no best.pt" in out and "ddpg (last policy)" in out
    assert json.loads((tmp_path / "ev" / "evaluation.json").read_text())["policy"] == "last"
