"""A task written only as files trains, evaluates and demos over Zenoh from the command line.

The files a user writes: a third-party FMU (pythonfmu's Oscillator, a mass-spring-damper: not a
car, not built by pomsrl), a scenario that drives its force, a task file and the task's training
config. No Python of the user's. The demo's episode, replayed in this process with the actions it
recorded, gives the rewards and robustness it recorded over the three processes, float for float.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pythonfmu_build import build_with_pythonfmu

from pomsrl.tasks.env import TaskEnv

SCENARIO = """
[simulation]
dt = 0.1
stop_time = 10.0

[instances.spring]
fmu = "{fmu}"
parameters = {{ k = 4.0, c = 0.1 }}

[actions.push]
quantity = "force"
unit = "N"
range = [-4.0, 4.0]
to = "spring.F"

[signals]
x = "spring.x"
v = "spring.v"

[randomize]
"spring.x0" = [-0.8, 0.8]
"""

TASK = """
[task]
description = "Damp the oscillation: keep the mass within 1 m of rest."
scenario = "spring.toml"

[observation]
x = 1.0
v = 2.0

[reward.still]
expression = "-x * x - 0.1 * v * v"

[truncation]
max_steps = 30

[spec]
formula = "historically[0, 0.3](scale[1](x < 1) and scale[1](x > -1))"

[training]
config = "train.toml"
"""

TRAINING = """
seed = 0

[env]
id = "pomsrl.tasks:pomsrl/Task-v0"

[agent]
actor_hidden = [16]
critic_hidden = [16]
batch_size = 16

[train]
total_steps = 240
learning_starts = 60
n_envs = 1
eval_every = 120
eval_episodes = 2
checkpoint_every = 120
"""


def _pomsrl(*arguments: str, cwd: Path) -> subprocess.CompletedProcess:
    done = subprocess.run(
        [sys.executable, "-m", "pomsrl", *arguments], cwd=cwd, capture_output=True, text=True, timeout=300, check=False
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done


@pytest.fixture(scope="module")
def user_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("user")
    fmu = build_with_pythonfmu("Oscillator", folder / "fmus")
    (folder / "spring.toml").write_text(SCENARIO.format(fmu=fmu))
    (folder / "damp.toml").write_text(TASK)
    (folder / "train.toml").write_text(TRAINING)
    return folder


def test_trains_evaluates_and_demos_over_zenoh_from_files(user_folder):
    _pomsrl("train", "--task", "damp.toml", "--algo", "pom-sddpg", "--out", "run", "--no-progress", cwd=user_folder)
    assert (user_folder / "run" / "best.pt").exists()

    _pomsrl("evaluate", "run", "--episodes", "2", "--clauses", "--out", "scored", cwd=user_folder)
    scored = json.loads((user_folder / "scored" / "evaluation.json").read_text())
    assert len(scored["episodes"]) == 2
    (clauses,) = scored["clauses"].values()
    assert [c["clause"] for c in clauses["clauses"]] == ["(x < 1.0)", "(x > (-1.0))"]  # scale 1 prints as none

    shown = _pomsrl("demo", "--agent", "run", "--episodes", "1", "--seed", "3", "--out", "demo", cwd=user_folder)
    assert "services stopped: cosim exit 0, monitor exit 0" in shown.stdout
    with open(user_folder / "demo" / "steps.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[3:] == ["push", "reward", "rho", "x", "v"]
    assert len(rows) == 30  # the task's truncation; no termination

    env = TaskEnv(user_folder / "damp.toml")
    try:
        env.reset(seed=3)
        for row in rows:
            _, reward, _, _, info = env.step(np.array([float(row["push"])], dtype=np.float32))
            recorded = (float(row["reward"]), float(row["rho"]), float(row["x"]))
            assert (reward, info["rho"], info["signals"]["x"]) == recorded
    finally:
        env.close()
