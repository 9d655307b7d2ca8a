"""The car-following environment over the real FMUs and the real monitor."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from pomsrl.carfollowing import ENV_ID
from pomsrl.carfollowing.env import FEATURES, CarFollowingEnv
from pomsrl.carfollowing.rewards import FollowingReward
from pomsrl.cosim.errors import ScenarioError
from pomsrl.monitor import evaluate


@pytest.fixture(scope="module")
def env():
    environment = CarFollowingEnv()
    yield environment
    environment.close()


def rollout(env: CarFollowingEnv, seed: int, steps: int, policy=None):
    observation, info = env.reset(seed=seed)
    rows = [(observation, 0.0, info["rho"])]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        random_action = rng.uniform(-1, 1, 2).astype(np.float32)
        action = policy(observation) if policy else random_action
        observation, reward, terminated, truncated, info = env.step(action)
        rows.append((observation, reward, info["rho"]))
        if terminated or truncated:
            break
    return rows


def test_passes_gymnasium_check_env(env) -> None:
    check_env(env, skip_render_check=True)


def test_registered_id_makes_the_environment() -> None:
    made = gym.make(ENV_ID)
    try:
        observation, _ = made.reset(seed=0)
        assert observation.shape == (len(FEATURES),)
    finally:
        made.close()


def test_the_spec_horizon_is_stated_in_steps(env) -> None:
    # historically[0,2](... once[0,2] ...) has horizon 4 s = 40 steps at dt = 0.1 s: h = 41
    assert env.spec_horizon_steps == 40
    assert env.observation_space.shape == (len(FEATURES),)


def test_same_seed_same_episode_other_seed_other_episode(env) -> None:
    first, second, other = rollout(env, 11, 120), rollout(env, 11, 120), rollout(env, 12, 120)
    assert len(first) == len(second)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1] == b[1] and a[2] == b[2]
    assert not np.array_equal(first[5][0], other[5][0])


def _recorded_episode(env: CarFollowingEnv, seed: int, steps: int) -> tuple[dict[str, np.ndarray], list[float]]:
    env.reset(seed=seed)
    names = env.monitor.signals
    trace = {name: [env.signals[name]] for name in names}
    online = [env.monitor.robustness]
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(np.array([0.3, 0.0], dtype=np.float32))
        for name in names:
            trace[name].append(env.signals[name])
        online.append(info["rho"])
        if terminated or truncated:
            break
    return {k: np.array(v) for k, v in trace.items()}, online


def test_robustness_equals_the_offline_evaluation_of_the_recorded_signals(env) -> None:
    trace, online = _recorded_episode(env, 21, 80)
    offline = evaluate(env.formula, trace, env.scenario.dt, derived=env.derived_signals)
    np.testing.assert_array_equal(np.array(online), offline)


def test_robustness_equals_the_brute_force_definition(env) -> None:
    """The env's online rho against an oracle written from the semantics, not the lowered program."""
    from pstl_reference import robustness

    trace, online = _recorded_episode(env, 22, 120)
    columns = dict(trace)
    for signal in env.derived_signals:  # the safe distances, from the CasADi functions themselves
        columns[signal.name] = np.array(
            [float(signal.function(*values)) for values in zip(*(trace[name] for name in signal.inputs))]
        )
    expected = robustness(env.formula.root, columns, env.scenario.dt)
    np.testing.assert_allclose(np.array(online), np.array(expected), rtol=0, atol=1e-9)


def test_reward_is_the_following_reward_of_the_true_signals_and_rho_is_reported(env) -> None:
    env.reset(seed=4)
    _, reward, _, _, info = env.step(np.array([0.6, 0.0], dtype=np.float32))
    signals = env.signals
    expected = FollowingReward(crash_penalty=-env.scenario.steps)(
        signals["v_true"], signals["d_f_true"], signals["lat_offset"], False
    )
    assert reward == pytest.approx(expected)
    assert info["reward"] == reward
    assert math.isfinite(info["rho"]) and info["sat"] == (info["rho"] >= 0)


def test_action_zero_keeps_the_speed(env) -> None:
    env.reset(seed=6)
    v0 = env.signals["v_true"]
    for _ in range(10):
        env.step(np.zeros(2, dtype=np.float32))
    assert env.signals["v_true"] == pytest.approx(v0, abs=1e-9)
    assert env.signals["lat_offset"] == 0.0


def test_full_throttle_into_a_braking_front_car_terminates_with_the_collision_penalty() -> None:
    env = CarFollowingEnv()
    try:
        rows = rollout(env, 2, 400, policy=lambda _: np.array([1.0, 0.0], dtype=np.float32))
        _, reward, _ = rows[-1]
        assert reward < -env.scenario.steps + 2  # R_c = -(episode steps) on the last step
        assert env.sim.terminated_by == "collision_front"
        assert env.sim.time < env.scenario.stop_time
    finally:
        env.close()


def test_truncates_at_the_stop_time_without_collision(env) -> None:
    # Brake to standstill immediately: the rear IDM car stops behind, nothing collides.
    rows = rollout(env, 8, 1000, policy=lambda _: np.array([-0.2, 0.0], dtype=np.float32))
    assert len(rows) == env.scenario.steps + 1
    assert env.sim.terminated_by is None


@pytest.mark.parametrize("vector", ["sync", "async"])
def test_vector_environments_reproduce_the_single_environment(vector: str) -> None:
    make = lambda: CarFollowingEnv()
    kind = gym.vector.SyncVectorEnv if vector == "sync" else gym.vector.AsyncVectorEnv
    envs = kind([make, make])
    try:
        observations, _ = envs.reset(seed=[31, 32])
        actions = np.array([[0.5, 0.0], [-0.5, 0.01]], dtype=np.float32)
        for _ in range(20):
            observations, rewards, *_ = envs.step(actions)
    finally:
        envs.close()
    single = make()
    try:
        single.reset(seed=32)
        for _ in range(20):
            expected, reward, *_ = single.step(actions[1])
    finally:
        single.close()
    np.testing.assert_array_equal(observations[1], expected)
    assert rewards[1] == reward


def test_unknown_option_lists_the_valid_ones() -> None:
    with pytest.raises(
        ScenarioError, match=r"unknown car-following option\(s\) specs; valid options: .*spec.*; did you mean 'spec'\?"
    ):
        CarFollowingEnv(specs="historically(d_f > 0)")


def test_unknown_safe_distance_parameter_is_refused() -> None:
    from pomsrl.monitor.safety import SafeDistanceError

    with pytest.raises(
        SafeDistanceError, match=r"unknown key\(s\) t_reaction in safe_distance_params; valid keys: b_ego_min"
    ):
        CarFollowingEnv(safe_distance_params={"t_reaction": 1.0})


def test_bad_action_is_refused(env) -> None:
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be 2 finite numbers"):
        env.step(np.array([np.nan, 0.0]))


def test_leaving_the_road_is_a_crash_with_the_penalty() -> None:
    env = CarFollowingEnv()
    try:
        rows = rollout(env, 3, 300, policy=lambda _: np.array([0.0, 1.0], dtype=np.float32))
        _, reward, _ = rows[-1]
        assert env.sim.terminated_by == "off_road"
        assert reward < -env.scenario.steps + 2
    finally:
        env.close()


def test_spec_over_an_unknown_signal_is_refused_by_name() -> None:
    with pytest.raises(ScenarioError, match=r"the spec reads d_side, which \[signals\] does not define"):
        CarFollowingEnv(spec="historically[0,1](d_side > 1)")


def test_braking_limits_are_read_from_the_scenario(env, tmp_path) -> None:
    assert env.safe_distance_params.b_front_max == env.scenario.instances["front"].parameters["a_max"]
    assert env.safe_distance_params.b_rear_min == env.scenario.instances["rear"].parameters["b_max"]
    text = env.scenario.path.read_text().replace("a_max = 8.0, v_min", "a_max = 6.5, v_min")
    changed = tmp_path / "gentle_front.toml"
    changed.write_text(text)
    other = CarFollowingEnv(scenario=str(changed))
    try:
        assert other.safe_distance_params.b_front_max == 6.5
        assert other.derived_signals[0].description != env.derived_signals[0].description
    finally:
        other.close()


def test_pom_sddpg_takes_h_from_the_spec_horizon(tmp_path) -> None:
    from pomsrl.agents.config import config_from_dict
    from pomsrl.agents.training import Trainer

    cfg = config_from_dict({"env": {"id": "pomsrl.carfollowing:pomsrl/CarFollowing-v0"}}, "pom-sddpg", 0)
    trainer = Trainer(cfg, tmp_path)
    try:
        assert trainer.history == trainer.envs.envs[0].unwrapped.spec_horizon_steps + 1 == 41
        assert trainer.obs_dim == 41 * len(FEATURES)
    finally:
        trainer.close()
