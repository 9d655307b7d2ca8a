"""The car-following environment over the real FMUs and the real monitor."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import agents
from agents.car_following_env import FEATURES, CarFollowingEnv
from agents.history import RollingHistory
from agents.rewards import RewardConfig, car_following_reward, lane_reward, speed_reward
from cosim.errors import ScenarioError
from monitor import OnlineMonitor, evaluate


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
        random_action = np.array([rng.uniform(-1, 1), rng.uniform(-0.02, 0.02)], dtype=np.float32)
        action = policy(observation) if policy else random_action
        observation, reward, terminated, truncated, info = env.step(action)
        rows.append((observation, reward, info["rho"]))
        if terminated or truncated:
            break
    return rows


def test_passes_gymnasium_check_env(env) -> None:
    check_env(env, skip_render_check=True)


def test_registered_id_makes_the_environment() -> None:
    made = gym.make(agents.ENV_ID, history=1)
    try:
        observation, _ = made.reset(seed=0)
        assert observation.shape == (len(FEATURES),)
    finally:
        made.close()


def test_history_length_is_the_spec_horizon_plus_one(env) -> None:
    # historically[0,2](... once[0,2] ...) has horizon 4 s = 40 steps at dt = 0.1 s
    assert env.history_length == 41
    assert env.observation_space.shape == (41 * len(FEATURES),)


def test_first_observation_repeats_the_first_state(env) -> None:
    observation, _ = env.reset(seed=5)
    frames = observation.reshape(env.history_length, len(FEATURES))
    assert np.all(frames == frames[-1])
    observation, *_ = env.step(np.zeros(2, dtype=np.float32))
    frames = observation.reshape(env.history_length, len(FEATURES))
    assert np.all(frames[:-1] == frames[0]) and not np.all(frames[-1] == frames[0])


def test_same_seed_same_episode_other_seed_other_episode(env) -> None:
    first, second, other = rollout(env, 11, 120), rollout(env, 11, 120), rollout(env, 12, 120)
    assert len(first) == len(second)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1] == b[1] and a[2] == b[2]
    assert not np.array_equal(first[5][0], other[5][0])


def test_robustness_equals_the_offline_evaluation_of_the_recorded_signals(env) -> None:
    env.reset(seed=21)
    names = env.monitor.signals
    trace = {name: [env.signals[name]] for name in names}
    online = [env.monitor.robustness]
    for _ in range(80):
        _, _, terminated, truncated, info = env.step(np.array([0.3, 0.0], dtype=np.float32))
        for name in names:
            trace[name].append(env.signals[name])
        online.append(info["rho"])
        if terminated or truncated:
            break
    offline = evaluate(env.formula, {k: np.array(v) for k, v in trace.items()}, env.scenario.dt,
                       derived=_derived_of(env))
    np.testing.assert_array_equal(np.array(online), offline)


def _derived_of(env: CarFollowingEnv):
    from monitor.safety import SafeDistanceParams, safe_distance_signals

    return safe_distance_signals(SafeDistanceParams.from_mapping(env.config.safe_distance_params), env.config.safe_distance)


def test_reward_is_the_paper_reward_plus_eta_rho() -> None:
    shaped = CarFollowingEnv(eta=0.5, history=1)
    try:
        shaped.reset(seed=4)
        _, reward, _, _, info = shaped.step(np.array([0.6, 0.0], dtype=np.float32))
        signals = shaped.signals
        unshaped = car_following_reward(signals["v_true"], signals["lat_offset"], False, RewardConfig())
        assert info["reward_unshaped"] == pytest.approx(unshaped)
        assert reward == pytest.approx(unshaped + 0.5 * info["rho"])
        assert info["sat"] == (info["rho"] >= 0)
    finally:
        shaped.close()


def test_reward_terms_follow_the_printed_formulas() -> None:
    config = RewardConfig(v_max=15.0)
    assert speed_reward(15.0, config) == 1.0
    assert speed_reward(13.0, config) == pytest.approx(math.exp(-4.0))
    assert speed_reward(15.01, config) == -1.0
    assert lane_reward(-0.5) == pytest.approx(math.exp(-0.5))
    assert car_following_reward(15.0, 0.0, True, config) == pytest.approx(2.0 - 1000.0)


def test_full_throttle_into_a_braking_front_car_terminates_with_the_collision_penalty() -> None:
    env = CarFollowingEnv(history=1)
    try:
        rows = rollout(env, 2, 400, policy=lambda _: np.array([1.0, 0.0], dtype=np.float32))
        _, reward, _ = rows[-1]
        assert reward < -900  # R_c = -1000 on the last step
        assert env.sim.terminated_by == "collision_front"
        assert env.sim.time < env.scenario.stop_time
    finally:
        env.close()


def test_truncates_at_the_stop_time_without_collision(env) -> None:
    # Brake to standstill immediately: the rear IDM car stops behind, nothing collides.
    rows = rollout(env, 8, 1000, policy=lambda _: np.array([-0.2, 0.0], dtype=np.float32))
    assert len(rows) == env.scenario.steps + 1
    assert env.sim.terminated_by is None


def test_history_matches_the_agents_rolling_history(env) -> None:
    single = CarFollowingEnv(history=1)
    try:
        history = RollingHistory((len(FEATURES),), env.history_length)
        stacked_rows = rollout(env, 9, 60, policy=lambda _: np.array([0.2, 0.0], dtype=np.float32))
        single_rows = rollout(single, 9, 60, policy=lambda _: np.array([0.2, 0.0], dtype=np.float32))
        rebuilt = [history.reset(single_rows[0][0])] + [history.push(row[0]) for row in single_rows[1:]]
        for (stacked, *_), expected in zip(stacked_rows, rebuilt):
            np.testing.assert_array_equal(stacked, expected)
    finally:
        single.close()


@pytest.mark.parametrize("vector", ["sync", "async"])
def test_vector_environments_reproduce_the_single_environment(vector: str) -> None:
    make = lambda: CarFollowingEnv(history=1)  # noqa: E731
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
    with pytest.raises(ScenarioError, match=r"unknown car-following option\(s\) etta; valid: .*eta"):
        CarFollowingEnv(etta=1.0)


def test_unknown_safe_distance_parameter_is_refused() -> None:
    from monitor.safety import SafeDistanceError

    with pytest.raises(SafeDistanceError, match=r"safe_distance_params: unknown keys \['t_reaction'\]"):
        CarFollowingEnv(safe_distance_params={"t_reaction": 1.0})


def test_bad_action_is_refused(env) -> None:
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be 2 finite numbers"):
        env.step(np.array([np.nan, 0.0]))


def test_leaving_the_road_is_a_crash_with_the_penalty() -> None:
    env = CarFollowingEnv(history=1)
    try:
        rows = rollout(env, 3, 300, policy=lambda _: np.array([0.5, 1.0], dtype=np.float32))
        _, reward, _ = rows[-1]
        assert env.sim.terminated_by == "off_road"
        assert reward < -900
    finally:
        env.close()


def test_spec_over_an_unknown_signal_is_refused_by_name() -> None:
    with pytest.raises(ScenarioError, match=r"the spec reads d_side, which \[signals\] does not define"):
        CarFollowingEnv(spec="historically[0,1](d_side > 1)")


def test_history_is_not_stacked_twice(tmp_path) -> None:
    from agents.config import config_from_dict
    from agents.errors import AgentConfigError
    from agents.training import Trainer

    cfg = config_from_dict({"env": {"id": "agents:pomsrl/CarFollowing-v0"}}, "pom-sddpg", 0)
    with pytest.raises(AgentConfigError, match=r"agent.history = 41 stacks states that env .* already stacks \(41"):
        Trainer(cfg, tmp_path)


def test_reward_is_not_shaped_twice(tmp_path) -> None:
    from agents.config import config_from_dict
    from agents.errors import AgentConfigError
    from agents.training import Trainer

    cfg = config_from_dict({"env": {"id": "agents:pomsrl/CarFollowing-v0", "kwargs": {"history": 1, "eta": 0.5}}},
                           "rrs-sddpg", 0)
    with pytest.raises(AgentConfigError, match=r"both the run \(eta = 1.0\) and env .* \(eta = 0.5\) shape the reward"):
        Trainer(cfg, tmp_path)
