"""The shipped scenario suite: every scenario loads into the environment, says its hazard, and
IDM collides (rear-ended) on at least a fifth of the 20 held-out evaluation episodes of the
hazardous ones."""

from __future__ import annotations

import pytest

from pomsrl.agents.evaluation import evaluate_policy
from pomsrl.agents.seeding import eval_episode_seed
from pomsrl.carfollowing.baselines import baseline_policy
from pomsrl.carfollowing.defaults import scenario_file
from pomsrl.carfollowing.env import CarFollowingConfig, CarFollowingEnv

SUITE = ("tailgater", "cut_in", "noisy_sensors", "stop_and_go", "close_brake")
HAZARDOUS = ("tailgater", "cut_in", "close_brake")
EVAL_SEED, EPISODES = 1_000_000, 20  # what `pomsrl evaluate` uses


def idm_rows(name: str) -> list[dict]:
    env = CarFollowingEnv(CarFollowingConfig(scenario=name))
    try:
        return evaluate_policy([env], baseline_policy("idm", env), history=1, episodes=EPISODES, eval_seed=EVAL_SEED)
    finally:
        env.close()


@pytest.mark.parametrize("name", SUITE)
def test_scenario_loads_with_the_default_signals_and_states_its_hazard(name: str) -> None:
    path = scenario_file(name)
    first = path.read_text().splitlines()[0]
    assert first.startswith("# ") and ":" in first, f"{path} must open with '# <Name>: <hazard>'"
    env = CarFollowingEnv(CarFollowingConfig(scenario=name))
    try:
        assert set(env.scenario.signals) >= {"d_f", "d_b", "v", "v_f", "v_b", "a", "lat_offset", "psi", "v_true"}
        assert set(env.scenario.termination) == {"collision_front", "collision_rear", "off_road"}
        env.reset(seed=1)
        _, _, terminated, truncated, info = env.step(env.action_space.sample() * 0)
        assert (terminated, truncated) == (False, False) and info["rho"] == info["rho"]
    finally:
        env.close()


@pytest.mark.parametrize("name", HAZARDOUS)
def test_idm_is_rear_ended_on_a_fifth_of_the_held_out_episodes(name: str) -> None:
    # IDM answers a short gap ahead with its hardest brake; the tailgater behind cannot follow.
    rows = idm_rows(name)
    rear_ended = sum(row["ended_by"] == "collision_rear" for row in rows)
    assert rear_ended >= 0.2 * EPISODES, f"{name}: IDM rear-ended on only {rear_ended} of {EPISODES} episodes"


def test_cut_in_gap_is_the_nearest_in_lane_car() -> None:
    env = CarFollowingEnv(CarFollowingConfig(scenario="cut_in"))
    try:
        env.reset(seed=eval_episode_seed(EVAL_SEED, 0))
        sim, t_enter = env.sim, None
        seen_both = set()
        for _ in range(80):
            env.step(env.action_space.sample() * 0)
            in_lane = sim.read("cutter.in_lane")
            front_gap = sim.read("front.x") - 4.5 - sim.read("ego.x")
            cutter_gap = sim.read("cutter.x") - 4.5 - sim.read("ego.x")
            expected = cutter_gap if in_lane else front_gap
            assert env.signals["d_f_true"] == pytest.approx(expected, abs=1e-9)
            assert sim.read("sensor.v_f_true") == (sim.read("cutter.v") if in_lane else sim.read("front.v"))
            assert cutter_gap < front_gap  # the cutter stays the nearer car
            seen_both.add(in_lane)
            if in_lane and t_enter is None:
                t_enter = sim.time
        assert seen_both == {0.0, 1.0}
        assert t_enter is not None and 2.0 <= t_enter <= 3.6
    finally:
        env.close()
