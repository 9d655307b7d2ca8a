"""The car-following shield: kinematics, clamping, and a whole episode on the real FMUs."""

from __future__ import annotations

import numpy as np
import pytest

from pomsrl.carfollowing.env import FEATURES, CarFollowingEnv
from pomsrl.carfollowing.shield import CarFollowingShield, travel


@pytest.fixture(scope="module")
def env():
    environment = CarFollowingEnv()
    yield environment
    environment.close()


def observation(d_f: float, v: float, v_f: float, lat_offset: float = 0.0, psi: float = 0.0) -> np.ndarray:
    scales = dict(FEATURES)
    state = np.zeros(len(FEATURES), dtype=np.float32)
    for name, value in (("d_f", d_f), ("d_b", 30.0), ("v", v), ("v_f", v_f), ("lat_offset", lat_offset), ("psi", psi)):
        state[[n for n, _ in FEATURES].index(name)] = value / scales[name]
    return np.concatenate([np.zeros(len(FEATURES) * 3, dtype=np.float32), state])  # an h = 4 history


def test_travel_stops_without_reversing() -> None:
    assert travel(10.0, 2.0, 0.5) == pytest.approx((5.25, 11.0))
    assert travel(1.0, -5.0, 1.0) == pytest.approx((0.1, 0.0))  # stops after 0.2 s


def test_safe_action_passes_unchanged(env) -> None:
    shield = CarFollowingShield.from_env(env)
    action = np.array([1.0, 0.3], dtype=np.float32)
    assert shield(observation(200.0, 20.0, 20.0), action) is action


def test_unsafe_acceleration_is_clamped_to_the_largest_safe_value(env) -> None:
    shield = CarFollowingShield.from_env(env)
    d_f_safe = shield.d_f_safe(20.0, 20.0)
    obs = observation(d_f_safe + 0.5, 20.0, 20.0)
    clamped = shield(obs, np.array([1.0, 0.3], dtype=np.float32))
    assert clamped[1] == np.float32(0.3)  # steering untouched: centred and straight, 0.3 is safe
    a = float(clamped[0])
    assert -1.0 < a < 1.0
    assert shield.margin(d_f_safe + 0.5, 20.0, 20.0, a) >= 0.0
    assert shield.margin(d_f_safe + 0.5, 20.0, 20.0, a + 1e-6) < 0.0


def test_hopeless_state_gets_full_braking(env) -> None:
    shield = CarFollowingShield.from_env(env)
    clamped = shield(observation(1.0, 30.0, 0.0), np.array([0.5, 0.0], dtype=np.float32))
    assert clamped[0] == -1.0


def test_full_throttle_behind_a_braking_car_is_kept_collision_free(env) -> None:
    """Without the shield this policy hits the front car (test_car_following_env)."""
    shield = CarFollowingShield.from_env(env)
    obs, _ = env.reset(seed=2)
    interventions = 0
    for _ in range(env.scenario.steps):
        proposal = np.array([1.0, 0.0], dtype=np.float32)
        action = shield(obs, proposal)
        interventions += int(not np.array_equal(action, proposal))
        obs, _, terminated, truncated, info = env.step(action)
        assert info.get("terminated_by") is None
        if terminated or truncated:
            break
    assert env.sim.terminated_by is None and interventions > 10


def test_training_config_attaches_the_shield(tmp_path) -> None:
    from pomsrl.agents.config import config_from_dict
    from pomsrl.agents.training import Trainer

    cfg = config_from_dict(
        {
            "env": {"id": "pomsrl.carfollowing:pomsrl/CarFollowing-v0"},
            "agent": {"actor_hidden": [8], "critic_hidden": [8], "batch_size": 16},
            "train": {"total_steps": 100, "learning_starts": 100, "progress": False, "shield": "car-following"},
        },
        "ddpg",
        0,
    )
    trainer = Trainer(cfg, tmp_path)
    try:
        assert isinstance(trainer.shield, CarFollowingShield)
        assert trainer.shield.b_front_max == trainer.envs.envs[0].unwrapped.safe_distance_params.b_front_max
    finally:
        trainer.close()


def test_unknown_shield_name_is_refused(tmp_path) -> None:
    from pomsrl.agents.config import config_from_dict
    from pomsrl.agents.errors import AgentConfigError
    from pomsrl.agents.training import Trainer

    cfg = config_from_dict(
        {"env": {"id": "pomsrl.carfollowing:pomsrl/CarFollowing-v0"}, "train": {"shield": "rss"}}, "ddpg", 0
    )
    with pytest.raises(AgentConfigError, match=r"unknown shield 'rss'; registered: car-following"):
        Trainer(cfg, tmp_path)


def test_steering_towards_the_edge_is_clamped_to_the_largest_recoverable_angle(env) -> None:
    shield = CarFollowingShield.from_env(env)
    obs = observation(200.0, 15.0, 15.0, lat_offset=0.75, psi=0.02)  # near the left edge, heading out
    clamped = shield(obs, np.array([0.0, 1.0], dtype=np.float32))
    assert clamped[0] == 0.0  # acceleration untouched
    s = float(clamped[1])
    assert s < 1.0
    assert shield.lateral_margin(0.75, 0.02, 15.0, s) >= 0.0
    assert shield.lateral_margin(0.75, 0.02, 15.0, s + 1e-6) < 0.0
    assert shield(obs, np.array([0.0, -1.0], dtype=np.float32))[1] == -1.0  # steering back in passes


def test_full_steering_with_the_shield_never_leaves_the_lane_clause(env) -> None:
    """Without the shield full steering leaves the road in 3.4 s (test_task); with it the car stays in lane."""
    from pomsrl.carfollowing.defaults import LANE_MARGIN

    shield = CarFollowingShield.from_env(env)
    for steering in (1.0, -1.0):
        obs, _ = env.reset(seed=5)
        worst = 0.0
        for _ in range(150):
            obs, _, terminated, truncated, info = env.step(shield(obs, np.array([0.0, steering], dtype=np.float32)))
            worst = max(worst, abs(env.signals["lat_offset"]))
            if terminated or truncated:
                break
        assert info.get("terminated_by") != "off_road"
        assert 0.5 * LANE_MARGIN < worst <= LANE_MARGIN
