"""In-process: a hanging or crashing FMU ends simulate and train with
an error naming instance, FMU, step and time, and simulate keeps the trajectory so far.

Before: a doStep that never returned hung ``pomsrl simulate`` and ``pomsrl train`` forever;
a segfault ended them with exit 139, an empty log and no trajectory. The FMU is built from C
on our framework (tests/cosim/faulty/Faulty) and misbehaves at a chosen step.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import tomli_w

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "cosim"))
from faulty_fmu import faulty_fmu, faulty_scenario

from pomsrl.carfollowing.defaults import scenario_file


def _pomsrl(*arguments: str, timeout: float = 120) -> tuple[subprocess.CompletedProcess, float]:
    started = time.monotonic()
    result = subprocess.run(
        [sys.executable, "-m", "pomsrl", *arguments], capture_output=True, text=True, timeout=timeout
    )
    return result, time.monotonic() - started


def _rows(path: Path) -> list[list[str]]:
    with path.open() as handle:
        return list(csv.reader(handle))


def test_simulate_stops_a_hanging_fmu_at_the_step_limit_and_keeps_the_trajectory(tmp_path):
    out = tmp_path / "run"
    result, seconds = _pomsrl(
        "simulate", str(faulty_scenario(tmp_path, 1, at_step=4)), "--out", str(out), "--step-timeout", "1"
    )
    assert result.returncode == 1
    assert (
        "error: instance 'bad' (Faulty.fmu) during step 4 (from t = 0.3 s; steps 1-3 were completed) did not "
        "return from its FMI call within the step limit of 1 s" in result.stderr
    )
    assert seconds < 30
    rows = _rows(out / "trajectory.csv")
    assert rows[0] == ["time", "push", "y"] and [r[2] for r in rows[1:]] == ["0.0", "1.0", "2.0", "3.0"]
    assert "did not return" in json.loads((out / "summary.json").read_text())["error"]


def test_simulate_reports_a_segfaulting_fmu_by_instance_and_step_and_keeps_the_trajectory(tmp_path):
    out = tmp_path / "run"
    result, _ = _pomsrl("simulate", str(faulty_scenario(tmp_path, 2, at_step=3)), "--out", str(out))
    assert result.returncode == 128 + 11
    assert (
        "error: the simulate process died from SIGSEGV in instance 'bad' (Faulty.fmu) during step 3 "
        "(from t = 0.2 s; steps 1-2 were completed)" in result.stderr
    )
    assert "Fatal Python error: Segmentation fault" in result.stderr  # the child's Python stack, kept
    assert [r[2] for r in _rows(out / "trajectory.csv")[1:]] == ["0.0", "1.0", "2.0"]


def test_simulate_of_a_good_fmu_leaves_no_spill_behind(tmp_path):
    out = tmp_path / "run"
    result, _ = _pomsrl("simulate", str(faulty_scenario(tmp_path, 0)), "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == []
    assert len(_rows(out / "trajectory.csv")) == 1 + 21


def test_train_stops_a_hanging_fmu_naming_it(tmp_path):
    # the case study's scenario with one more instance that hangs in its 30th step
    scenario = tmp_path / "hanging.toml"
    text = scenario_file("car_following").read_text()
    fmu = faulty_fmu(tmp_path)
    scenario.write_text(
        text.replace(
            "[actions.acceleration]",
            f'[instances.bad]\nfmu = "{fmu}"\nparameters = {{ fault = 1, at_step = 30 }}\n\n[actions.acceleration]',
        ).replace('fmu = "pomsrl:', f'fmu = "{_builtin()}/')
    )
    config = tmp_path / "train.toml"
    config.write_text(
        tomli_w.dumps(
            {
                "algo": "ddpg",
                "env": {"id": "pomsrl.carfollowing:pomsrl/CarFollowing-v0", "kwargs": {"scenario": str(scenario)}},
                "agent": {"actor_hidden": [8], "critic_hidden": [8], "batch_size": 8},
                "train": {"total_steps": 400, "learning_starts": 10, "eval_episodes": 1, "progress": False},
            }
        )
    )
    result, seconds = _pomsrl("train", "--config", str(config), "--out", str(tmp_path / "run"), "--step-timeout", "2")
    assert result.returncode == 1, result.stderr[-3000:]
    assert "error: instance 'bad' (Faulty.fmu) during step 30 (from t = 2.9 s" in result.stderr
    assert "within the step limit of 2 s" in result.stderr
    assert seconds < 60


def _builtin() -> str:
    from pomsrl.paths import fmu_dir

    return str(fmu_dir())
