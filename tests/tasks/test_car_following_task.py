"""Car following as a task file (``tasks/shipped/car_following.toml``) is pomsrl/CarFollowing-v0.

Its observation, reward (three expressions and the crash penalty) and spec (with the compiled
safe distances from ``[spec] derived_from``) give the environment's steps float for float, on
random drives and on ones that end in a crash; so the shipped policy scores the same on it, and a
training run on it is the same run.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
from tiny_run import tiny_config

from pomsrl.carfollowing.env import CarFollowingEnv
from pomsrl.tasks import TaskError, load_task
from pomsrl.tasks.env import TaskEnv


def _pomsrl(*arguments: str) -> subprocess.CompletedProcess:
    done = subprocess.run(
        [sys.executable, "-m", "pomsrl", *arguments], capture_output=True, text=True, timeout=300, check=False
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done


DRIVES = {
    "random": lambda rng: rng.uniform(-1, 1, (300, 2)) * [1.0, 0.02],
    "veering": lambda rng: np.column_stack([rng.uniform(-0.2, 0.2, 300), np.full(300, 0.3)]),  # leaves the road
    "ramming": lambda rng: np.column_stack([np.ones(300), np.zeros(300)]),  # runs into the front car
}


@pytest.mark.parametrize(("drive", "seed", "ended_by"), [
    ("random", 0, None), ("random", 1, None), ("veering", 2, "off_road"), ("ramming", 3, "collision_front"),
])  # fmt: skip
def test_steps_as_the_car_following_env_does(drive, seed, ended_by):
    task, env = TaskEnv("car_following"), CarFollowingEnv()
    try:
        observation, info = task.reset(seed=seed)
        expected, expected_info = env.reset(seed=seed)
        assert np.array_equal(observation, expected) and info["rho"] == expected_info["rho"]
        for step, action in enumerate(DRIVES[drive](np.random.default_rng(seed)).astype(np.float32)):
            observation, reward, terminated, truncated, info = task.step(action)
            expected, expected_reward, expected_end, expected_cut, expected_info = env.step(action)
            assert np.array_equal(observation, expected), step
            assert (reward, terminated, truncated) == (expected_reward, expected_end, expected_cut), step
            assert (info["rho"], info["terminated_by"]) == (expected_info["rho"], expected_info["terminated_by"])
            if terminated or truncated:
                break
        assert info["terminated_by"] == ended_by and step > 10
    finally:
        task.close()
        env.close()


def test_the_shipped_policy_scores_the_same_on_the_task(tmp_path):
    _pomsrl("evaluate", "pom-sddpg", "--out", str(tmp_path / "env"))
    _pomsrl("evaluate", "pom-sddpg", "--task", "car_following", "--out", str(tmp_path / "task"))
    on_env = json.loads((tmp_path / "env" / "evaluation.json").read_text())
    on_task = json.loads((tmp_path / "task" / "evaluation.json").read_text())
    assert len(on_env["episodes"]) == 20 and on_task["task"] == "car_following"
    assert [e["return"] for e in on_task["episodes"]] == [e["return"] for e in on_env["episodes"]]


def test_a_training_run_on_the_task_is_the_run_on_the_env(tmp_path):
    config = tmp_path / "tiny.toml"
    config.write_text(tiny_config(total_steps=900, learning_starts=300, eval_every=450, eval_episodes=2))
    _pomsrl("train", "--config", str(config), "--out", str(tmp_path / "env"), "--no-progress")
    _pomsrl("train", "--task", "car_following", "--config", str(config), "--out", str(tmp_path / "task"))
    for name in ("train.csv", "eval.csv"):
        with open(tmp_path / "env" / name) as env_rows, open(tmp_path / "task" / name) as task_rows:
            rows = list(csv.reader(task_rows))
            assert len(rows) > 2 and rows == list(csv.reader(env_rows)), name


def test_a_derived_from_that_cannot_be_used_is_named(tmp_path):
    text = (load_task("car_following").path).read_text()
    scenario = str(load_task("car_following").scenario)
    text = text.replace('"../../carfollowing/scenarios/car_following.toml"', repr(scenario).replace("'", '"'))
    for reference, message in [
        ("pomsrl.nowhere:f", "cannot import pomsrl.nowhere"),
        ("pomsrl.carfollowing.safety:nothing", "pomsrl.carfollowing.safety has no function nothing"),
        ("pomsrl.carfollowing.safety", 'expected "module:function"'),
    ]:
        path = tmp_path / "broken.toml"
        path.write_text(text.replace("pomsrl.carfollowing.safety:safe_distances", reference))
        with pytest.raises(TaskError, match=rf"\[spec\] derived_from '{reference}': .*{message}"):
            load_task(path)


def test_the_shield_built_from_the_task_clamps_as_the_envs_does():
    from pomsrl.carfollowing.shield import CarFollowingShield

    task, env = TaskEnv("car_following"), CarFollowingEnv()
    try:
        ours, theirs = CarFollowingShield.from_env(task), CarFollowingShield.from_env(env)
        rng = np.random.default_rng(0)
        observation, _ = task.reset(seed=0)
        clamped = 0
        for _ in range(200):
            proposal = rng.uniform(0, 1, 2).astype(np.float32)  # speeding up and veering: clamped
            action = ours(observation, proposal)
            assert np.array_equal(action, theirs(observation, proposal))
            clamped += not np.array_equal(action, proposal)
            observation, _, terminated, truncated, _ = task.step(action)
            if terminated or truncated:
                break
        assert clamped > 10  # the comparison saw interventions
    finally:
        task.close()
        env.close()


def test_a_policy_evaluated_on_a_task_it_cannot_read_is_refused(tmp_path):
    refused = subprocess.run(
        [sys.executable, "-m", "pomsrl", "evaluate", "pom-sddpg", "--task", "cartpole", "--out", str(tmp_path / "e")],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert refused.returncode == 1 and "Traceback" not in refused.stderr
    assert (
        "the task cartpole observes 4 values and takes 1 actions; the policy was trained on 8 and 2" in refused.stderr
    )
