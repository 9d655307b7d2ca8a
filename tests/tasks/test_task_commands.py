"""The commands on a task: train, evaluate (with the clause report) and compare, through the CLI."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

TINY = Path(__file__).resolve().parents[1] / "configs" / "tiny_task.toml"


def _pomsrl(*arguments: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pomsrl", *arguments], capture_output=True, text=True, timeout=600, check=False
    )


def test_train_then_evaluate_a_task_run_with_its_clauses(tmp_path):
    run = tmp_path / "run"
    trained = _pomsrl("train", "--task", "cartpole", "--config", str(TINY), "--out", str(run), "--no-progress")
    assert trained.returncode == 0, trained.stderr[-2000:]
    assert "pomsrl/Task-v0" in (run / "config.toml").read_text()
    evaluated = _pomsrl("evaluate", str(run), "--episodes", "2", "--clauses", "--out", str(tmp_path / "evaluation"))
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]
    record = json.loads((tmp_path / "evaluation" / "evaluation.json").read_text())["clauses"]
    (clauses,) = record.values()
    assert [c["clause"] for c in clauses["clauses"]][0] == "scale[2.4](x < 2.4)"
    assert abs(sum(c["share"] for c in clauses["clauses"]) - 1.0) < 1e-9
    refused = _pomsrl("evaluate", str(run), "--spec", "paper", "--out", str(tmp_path / "other-spec"))
    assert refused.returncode == 1 and "Traceback" not in refused.stderr
    assert "this evaluation runs on the task cartpole, which names its own spec" in refused.stderr
    assert not (tmp_path / "other-spec").exists()  # refused before anything is written


def test_a_car_following_baseline_on_a_task_is_refused_naming_the_missing_signals(tmp_path):
    run = tmp_path / "run"
    assert _pomsrl("train", "--task", "cartpole", "--config", str(TINY), "--out", str(run)).returncode == 0
    refused = _pomsrl("evaluate", str(run), "--episodes", "1", "--baseline", "idm", "--out", str(tmp_path / "e"))
    assert refused.returncode == 1
    assert "controller 'idm' reads the signals d_f" in refused.stderr
    assert "Traceback" not in refused.stderr


def test_compare_on_a_task_trains_and_reports_without_car_references(tmp_path):
    out = tmp_path / "compare"
    compared = _pomsrl(
        "experiment", "compare", "--task", "cartpole", "--config", str(TINY), "--algos", "ddpg,pom-sddpg",
        "--seeds", "1", "--episodes", "3", "--jobs", "1", "--out", str(out),
    )  # fmt: skip
    assert compared.returncode == 0, compared.stderr[-2000:]
    assert (out / "report.md").exists()
    assert not (out / "baselines.json").exists()
    assert not list(out.glob("*/seed-0/shielded_test.json"))
    config = (out / "train_config.toml").read_text()
    assert 'task = "cartpole"' in config and "total_steps = 1500" in config  # 3 episodes of 500 steps
    rows = {row["algo"]: row for row in json.loads((out / "summary.json").read_text())["rows"]}
    for row in rows.values():  # an untrained pole falls: the task's terminations are the unsafe endings
        assert float(row["train_collisions"].split()[0]) > 3 and row["seeds_all_time_limit"] == "0/1"
        assert row["seeds_without_eval_crash"] == "0/1"  # its test episodes end by the task's ends too
    with (out / "ddpg" / "seed-0" / "test.csv").open() as file:
        (test,) = list(csv.DictReader(file))
    assert float(test["terminations"]) == float(test["episodes"]) - float(test["time_limit"]) > 0
    assert rows["ddpg"]["eval_crashes"] == int(float(test["terminations"]))  # the pole's falls, not 0 collisions
    assert float(test["failures"]) == 0  # no FMU or monitor failed: the pole's falls are no failure


def test_compare_refuses_car_baselines_on_a_task(tmp_path):
    refused = _pomsrl("experiment", "compare", "--task", "cartpole", "--baselines", "idm", "--out", str(tmp_path))
    assert refused.returncode == 1
    assert "car-following controllers" in refused.stderr


def test_demo_of_a_task_refuses_the_car_followers_idm(tmp_path):
    refused = _pomsrl("demo", "--task", "cartpole", "--policy", "idm", "--out", str(tmp_path / "demo"))
    assert refused.returncode == 1
    assert "the idm policy drives the car-following ego" in refused.stderr
    assert not (tmp_path / "demo").exists()  # refused before anything starts or is written


def test_demo_of_a_task_run_refuses_another_task(tmp_path):
    run = tmp_path / "run"
    assert _pomsrl("train", "--task", "cartpole", "--config", str(TINY), "--out", str(run)).returncode == 0
    other = tmp_path / "other.toml"
    other.write_text((Path(__file__).resolve().parents[2] / "tasks" / "shipped" / "cartpole.toml").read_text())
    refused = _pomsrl("demo", "--agent", str(run), "--task", str(other), "--out", str(tmp_path / "demo"))
    assert refused.returncode == 1
    assert "the agent was trained on the task cartpole" in refused.stderr
