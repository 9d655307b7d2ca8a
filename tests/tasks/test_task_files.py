"""Task files: a user's own task over a scenario of its own, and one clear error per mistake."""

from __future__ import annotations

import shutil
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import pomsrl.tasks  # noqa: F401 (registers pomsrl/Task-v0)
from pomsrl.cosim.shipped import CARTPOLE_SCENARIO
from pomsrl.tasks import TaskError, load_task
from pomsrl.tasks.task import SHIPPED_DIR, TRAINING_CONFIGS_DIR

TASK = """
[task]
scenario = "my_cartpole.toml"

[observation]
x = 2.4
theta = 0.2

[reward.upright]
expression = "1 - abs(theta) / 0.2"
weight = 2.0

[reward.centred]
expression = "-abs(x)"

[reward]
on_termination = -50.0

[termination]
drifted = "1.0 - abs(x)"

[truncation]
max_steps = 40

[spec]
formula = "historically[0, 0.1](scale[0.2](near < 0.2))"
derived = ["near = theta * theta"]
"""


@pytest.fixture
def own_task(tmp_path: Path) -> Path:
    shutil.copy(CARTPOLE_SCENARIO, tmp_path / "my_cartpole.toml")
    path = tmp_path / "balance.toml"
    path.write_text(TASK)
    return path


def test_a_task_of_ones_own_runs_with_its_reward_termination_and_truncation(own_task):
    env = gymnasium.make("pomsrl/Task-v0", task=str(own_task))
    observation, info = env.reset(seed=1)
    assert observation.shape == (2,)
    s = info["signals"]
    assert np.allclose(observation, [s["x"] / 2.4, s["theta"] / 0.2], atol=1e-7)
    steps = 0
    while True:
        steps += 1
        _, reward, terminated, truncated, info = env.step(np.zeros(1, dtype=np.float32))
        s = info["signals"]
        expected = 2.0 * (1 - abs(s["theta"]) / 0.2) - abs(s["x"]) + (-50.0 if terminated else 0.0)
        assert reward == pytest.approx(expected, abs=1e-12)
        assert info["rho"] == pytest.approx(min(info["rho"], (0.2 - s["theta"] ** 2) / 0.2))
        if terminated or truncated:
            break
    env.close()
    # with no force the pole falls within 40 steps from these small angles only rarely: either way
    # the episode ends by the scenario's pole_fell or the 40-step truncation, never runs on
    assert steps <= 40
    assert truncated or info["terminated_by"] in ("pole_fell", "cart_out", "drifted")


def test_the_shipped_task_is_found_by_name():
    task = load_task("cartpole")
    assert task.path == SHIPPED_DIR / "cartpole.toml"
    assert [name for name, _ in task.observation] == ["x", "x_dot", "theta", "theta_dot"]
    assert task.training_config == TRAINING_CONFIGS_DIR / "cartpole.toml"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            ("[truncation]", "[truncations]"),
            r"unknown table\(s\) truncations at the top of the task file; .*did you mean .truncation.\?",
        ),
        (("x = 2.4\n", "xx = 2.4\n"), r"\[observation\]: xx is not a signal of the scenario \(its \[signals\]: x, "),
        (("x = 2.4\n", "x = 0\n"), r"\[observation\] x: the scale must be > 0"),
        (('"-abs(x)"', '"-abs(y)"'), r"\[reward.centred\] expression.*y"),
        (('"-abs(x)"', '"-abs(x"'), r"\[reward.centred\] expression: cannot parse expression"),
        (("weight = 2.0", 'weight = "two"'), r"\[reward.upright\] weight: expected a finite number, got 'two'"),
        (("max_steps = 40", "max_steps = 0"), r"\[truncation\] max_steps: expected a whole number of steps >= 1"),
        (("near < 0.2", "far < 0.2"), r"\[spec\] formula: far is not a signal of the scenario"),
        (("near < 0.2", "near <"), r"\[spec\]: "),
        (('scenario = "my_cartpole.toml"', 'scenario = "nowhere"'), "scenario 'nowhere': no such file"),
        (("[spec]", "[specs]"), "unknown table"),
        (
            ("[spec]", '[training]\nconfig = "nowhere.toml"\n\n[spec]'),
            r"training config 'nowhere.toml': no such file .* \(shipped: cartpole\)",
        ),
    ],
)
def test_a_mistake_is_refused_naming_the_table_and_key(own_task, change, message):
    own_task.write_text(TASK.replace(*change))
    with pytest.raises(TaskError, match=message) as raised:
        load_task(own_task)
    assert str(own_task) in str(raised.value)


def test_a_missing_spec_table_says_what_each_table_holds(own_task):
    own_task.write_text(TASK[: TASK.index("[spec]")])
    with pytest.raises(TaskError, match=r"no \[spec\] table"):
        load_task(own_task)


def test_an_unknown_task_name_lists_the_shipped_ones():
    with pytest.raises(TaskError, match=r"no shipped task of that name \(shipped: car_following, cartpole\)"):
        load_task("cartpol")


def test_an_expression_that_fails_mid_episode_names_the_task_and_the_values(own_task):
    own_task.write_text(TASK.replace('"-abs(x)"', '"1 / (x - x)"'))
    env = gymnasium.make("pomsrl/Task-v0", task=str(own_task))
    env.reset(seed=0)
    with pytest.raises(TaskError, match=r"task balance: a reward expression failed at t = 0.02 s .* x = "):
        env.step(np.zeros(1, dtype=np.float32))
    env.close()


def test_a_task_without_a_training_config_says_to_give_one(own_task):
    task = load_task(own_task)
    assert task.training_config is None
    with pytest.raises(TaskError, match=r"task balance .* names no training config .*give one with --config"):
        task.required_training_config()
