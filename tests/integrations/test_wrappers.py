"""The monitor, shaping and h-history as wrappers of any Gymnasium env, and with Stable-Baselines3."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import pomsrl.tasks
from pomsrl.integrations import HistoryObservation, RobustnessMonitor
from pomsrl.monitor.errors import SignalError

LIMITS = "historically[0, 0.2](scale[2.4](x < 2.4) and scale[2.4](x > -2.4) and scale[0.2](theta < 0.2))"


def _closed_form(x: np.ndarray, theta: np.ndarray) -> list[float]:
    margin = np.minimum((2.4 - np.abs(x)) / 2.4, (0.2 - theta) / 0.2)
    return [margin[max(0, k - 10) : k + 1].min() for k in range(len(margin))]


def test_rho_and_shaping_on_gymnasiums_own_cartpole():
    env = RobustnessMonitor(gymnasium.make("CartPole-v1"), LIMITS, signals={"x": 0, "theta": 2}, dt=0.02, eta=0.5)
    observation, info = env.reset(seed=0)
    xs, thetas, rhos = [observation[0]], [observation[2]], [info["rho"]]
    rng = np.random.default_rng(0)
    while True:
        observation, reward, terminated, truncated, info = env.step(int(rng.integers(2)))
        xs.append(observation[0])
        thetas.append(observation[2])
        rhos.append(info["rho"])
        assert info["reward_env"] == 1.0
        assert reward == pytest.approx(1.0 + 0.5 * info["rho"], abs=1e-12)
        if terminated or truncated:
            break
    env.close()
    assert np.allclose(rhos, _closed_form(np.array(xs, dtype=np.float64), np.array(thetas)), atol=1e-6)
    assert env.spec_horizon_steps == 10


def test_signals_from_info_give_the_tasks_own_rho():
    """On pomsrl's cart-pole task, the wrapper reading info["signals"] computes the robustness the
    task's own monitor reports for the same spec."""
    spec = pomsrl.tasks.load_task("cartpole").spec
    env = RobustnessMonitor(
        gymnasium.make("pomsrl/Task-v0", task="cartpole"), spec, {"x": "x", "theta": "theta"}, dt=0.02, rho_key="rho2"
    )
    _, info = env.reset(seed=4)
    pairs = [(info["rho"], info["rho2"])]
    for force in np.random.default_rng(4).uniform(-1, 1, 200).astype(np.float32):
        _, _, terminated, truncated, info = env.step(np.array([force]))
        pairs.append((info["rho"], info["rho2"]))
        if terminated or truncated:
            break
    env.close()
    assert len(pairs) > 10 and all(own == wrapped for own, wrapped in pairs)


def test_a_signal_without_a_source_is_refused_naming_it():
    with pytest.raises(SignalError, match="the spec reads theta, which signals= does not say where to find"):
        RobustnessMonitor(gymnasium.make("CartPole-v1"), LIMITS, signals={"x": 0}, dt=0.02)


def test_a_missing_info_key_names_the_keys_there_are():
    env = RobustnessMonitor(gymnasium.make("CartPole-v1"), "x < 2", signals={"x": "cart"}, dt=0.02)
    with pytest.raises(SignalError, match=r"signal 'x' comes from info\['cart'\]"):
        env.reset(seed=0)


def test_the_history_is_the_last_h_observations_oldest_first_padded_with_the_first():
    env = HistoryObservation(gymnasium.make("CartPole-v1"), h=3)
    first, _ = env.reset(seed=0)
    assert first.shape == (12,) and env.observation_space.shape == (12,)
    assert np.array_equal(first[:4], first[4:8]) and np.array_equal(first[4:8], first[8:])
    second, *_ = env.step(0)
    third, *_ = env.step(1)
    assert np.array_equal(third[:8], second[4:]) and np.array_equal(second[:8], np.tile(first[:4], 2))
    env.close()


def test_stable_baselines3_td3_trains_on_a_shaped_task_with_the_history():
    """The lines docs/agents.md shows an SB3 user: TD3 on the cart-pole task, shaped by rho, with the
    h-history; a short run, then its deterministic policy steps the env."""
    from stable_baselines3 import TD3

    task = gymnasium.make("pomsrl/Task-v0", task="cartpole")
    shaped = RobustnessMonitor(task, pomsrl.tasks.load_task("cartpole").spec, {"x": "x", "theta": "theta"},
                               dt=0.02, eta=1.0, rho_key="rho_shaped")  # fmt: skip
    env = HistoryObservation(shaped, h=shaped.spec_horizon_steps + 1)
    model = TD3("MlpPolicy", env, learning_starts=100, seed=0, verbose=0, policy_kwargs={"net_arch": [16, 16]})
    model.learn(total_timesteps=300)
    observation, _ = env.reset(seed=1)
    action, _ = model.predict(observation, deterministic=True)
    _, reward, *_, info = env.step(action)
    assert observation.shape == (44,)
    assert reward == pytest.approx(info["reward_env"] + info["rho_shaped"], abs=1e-12)
    env.close()


def test_stable_baselines3_sac_trains_on_car_following_shaped_with_its_own_rho():
    """SAC on the car-following task (pomsrl's env as a task file): the wrapper recomputes the
    task's own spec from info["signals"], equal to the task's rho, and shapes with it."""
    from stable_baselines3 import SAC

    task = pomsrl.tasks.load_task("car_following")
    env = RobustnessMonitor(
        gymnasium.make("pomsrl/Task-v0", task="car_following"), task.spec,
        {name: name for name in ("d_f", "d_b", "v", "v_f", "v_b", "lat_offset")}, dt=0.1, eta=0.5,
        rho_key="rho_shaped", derived=task.provided_signals(),
    )  # fmt: skip
    model = SAC("MlpPolicy", env, learning_starts=50, seed=0, verbose=0, policy_kwargs={"net_arch": [16]})
    model.learn(total_timesteps=120)
    env.reset(seed=3)
    _, reward, *_, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["rho_shaped"] == info["rho"]  # the wrapper's monitor and the task's agree
    assert reward == pytest.approx(info["reward_env"] + 0.5 * info["rho"], abs=1e-12)
    env.close()
