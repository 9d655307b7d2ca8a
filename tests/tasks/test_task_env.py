"""pomsrl/Task-v0 on the shipped cart-pole task, against gymnasium's own CartPole-v1 and a closed form of rho;
both shipped tasks pass gymnasium's env checker."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.envs.classic_control.cartpole import CartPoleEnv

import pomsrl.tasks  # noqa: F401 (registers pomsrl/Task-v0)
from pomsrl.tasks.env import TaskEnv

STATE = ("x", "x_dot", "theta", "theta_dot")
X_LIMIT, THETA_LIMIT = 2.4, 12 * 2 * np.pi / 360
WINDOW = 11
"""Samples of historically[0, 0.2] at dt = 0.02 s."""


def _episode(seed: int, forces: np.ndarray) -> tuple[list[dict[str, float]], list[float], list[float], bool, str]:
    """One episode of pomsrl/Task-v0 with the force (N) of each step, until it ends."""
    env = gymnasium.make("pomsrl/Task-v0", task="cartpole")
    _, info = env.reset(seed=seed)
    signals, rhos, rewards = [info["signals"]], [info["rho"]], []
    terminated, ended_by = False, ""
    for force in forces:
        _, reward, terminated, truncated, info = env.step(np.array([force / 10.0], dtype=np.float32))
        signals.append(info["signals"])
        rhos.append(info["rho"])
        rewards.append(reward)
        if terminated or truncated:
            ended_by = info["terminated_by"] or "time_limit"
            break
    env.close()
    return signals, rhos, rewards, terminated, ended_by


def _gymnasium(start: dict[str, float], forces: np.ndarray) -> tuple[np.ndarray, list[float], bool]:
    """gymnasium's CartPole-v1 from the same state, each force as force_mag with the action's sign."""
    env = CartPoleEnv()
    env.reset(seed=0)
    env.state = np.array([start[name] for name in STATE], dtype=np.float64)
    states, rewards, terminated = [np.array(env.state)], [], False
    for force in forces:
        env.force_mag = abs(float(force))
        _, reward, terminated, _, _ = env.step(1 if force >= 0.0 else 0)
        states.append(np.array(env.state))
        rewards.append(float(reward))
        if terminated:
            break
    env.close()
    return np.array(states), rewards, terminated


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_steps_as_gymnasium_cartpole_does(seed):
    # forces the float32 action of the env can carry exactly (action = force / 10)
    forces = np.random.default_rng(seed).uniform(-1.0, 1.0, 500).astype(np.float32).astype(np.float64) * 10.0
    signals, _, rewards, terminated, ended_by = _episode(seed, forces)
    expected, expected_rewards, expected_terminated = _gymnasium(signals[0], forces)
    got = np.array([[row[name] for name in STATE] for row in signals])
    assert got.shape == expected.shape, "the episode ended at another step than gymnasium's"
    assert np.max(np.abs(got - expected)) <= 1e-12
    assert rewards == expected_rewards
    assert terminated and expected_terminated
    assert ended_by in ("cart_out", "pole_fell")


def test_a_balanced_pole_reaches_the_time_limit():
    """A hand-made balancing controller (a PD law on the angle and the position) is truncated at
    500 steps with return 500, as in CartPole-v1."""
    env = TaskEnv("cartpole")
    _, info = env.reset(seed=3)
    total, steps = 0.0, 0
    for steps in range(1, 600):
        s = info["signals"]
        force = 10.0 * np.clip(3.0 * s["theta"] + 0.5 * s["theta_dot"] + 0.1 * s["x"] + 0.2 * s["x_dot"], -1, 1)
        _, reward, terminated, truncated, info = env.step(np.array([force / 10.0], dtype=np.float32))
        total += reward
        assert not terminated, f"the controller dropped the pole at step {steps}"
        if truncated:
            break
    env.close()
    assert (steps, total) == (500, 500.0)


def test_rho_is_the_scaled_margin_of_the_nearer_limit_over_the_last_0_2_s():
    forces = np.random.default_rng(7).uniform(-10.0, 10.0, 500)
    signals, rhos, *_ = _episode(5, forces)
    x = np.array([row["x"] for row in signals])
    theta = np.array([row["theta"] for row in signals])
    margin = np.minimum((X_LIMIT - np.abs(x)) / X_LIMIT, (THETA_LIMIT - np.abs(theta)) / THETA_LIMIT)
    expected = [margin[max(0, k - WINDOW + 1) : k + 1].min() for k in range(len(margin))]
    assert np.allclose(rhos, expected, rtol=0, atol=1e-12)
    assert rhos[-1] < 0 <= rhos[0]


def test_states_its_spec_horizon_and_spaces():
    env = TaskEnv("cartpole")
    assert env.spec_horizon_steps == 10
    assert env.observation_space.shape == (4,)
    assert env.action_space.shape == (1,)
    env.close()


@pytest.mark.parametrize("task", ["cartpole", "car_following"])
def test_passes_gymnasiums_check_env(task):
    from gymnasium.utils.env_checker import check_env

    env = TaskEnv(task)
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()
