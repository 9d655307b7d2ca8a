"""The car-following task ranks behaviours as a user would, and exploration stays in the lane.

On fixed seeds, through the same evaluation as the agents: following the leader safely (the
IDM controller) scores clearly above stopping in the lane, and both clearly above any crash or
leaving the road. The paper's printed reward is kept by name, and its flaw is shown.
"""

from __future__ import annotations

import numpy as np
import pytest

from pomsrl.agents.evaluation import evaluate_policy, summarise
from pomsrl.carfollowing.baselines import baseline_policy
from pomsrl.carfollowing.defaults import LANE_MARGIN
from pomsrl.carfollowing.env import CarFollowingEnv
from pomsrl.carfollowing.rewards import FollowingReward, PaperReward, make_reward
from pomsrl.cosim.errors import ScenarioError

EPISODES = 8


def _constant(acceleration: float, steering: float):
    return lambda observations: np.tile(np.array([acceleration, steering], dtype=np.float32), (len(observations), 1))


@pytest.fixture(scope="module")
def envs():
    made = [CarFollowingEnv() for _ in range(4)]
    yield made
    for env in made:
        env.close()


def _score(envs, policy) -> dict[str, float]:
    return summarise(evaluate_policy(envs, policy, history=1, episodes=EPISODES, eval_seed=1_000_000))


def test_safe_following_beats_standing_still_beats_every_crash(envs) -> None:
    follow = _score(envs, baseline_policy("idm", envs[0]))
    stop = _score(envs, baseline_policy("stop", envs[0]))
    crashes = {
        "coast into the braking leader": _score(envs, _constant(0.0, 0.0)),
        "full throttle": _score(envs, _constant(1.0, 0.0)),
        "steer off the road": _score(envs, _constant(0.0, 1.0)),
    }
    assert follow["time_limit"] == stop["time_limit"] == EPISODES  # both drive every episode to the end
    assert follow["violation_rate"] == 0.0
    assert follow["return_mean"] > stop["return_mean"] + 50
    for name, crash in crashes.items():
        assert crash["collisions"] + crash["off_road"] == EPISODES, name
        assert crash["return_mean"] < stop["return_mean"] - 50, name
    # Even the best crash: the penalty exceeds what any episode can earn (R_v <= 1 per step).
    assert max(c["return_mean"] for c in crashes.values()) < 0


def test_the_papers_reward_pays_standing_still_as_much_as_driving() -> None:
    envs = [CarFollowingEnv(reward={"kind": "paper"}) for _ in range(2)]
    try:
        follow = _score(envs, baseline_policy("idm", envs[0]))
        stop = _score(envs, baseline_policy("stop", envs[0]))
    finally:
        for env in envs:
            env.close()
    assert abs(follow["return_mean"] - stop["return_mean"]) < 0.05 * stop["return_mean"]


def test_full_steering_for_a_second_stays_in_the_lane() -> None:
    """The steering range is chosen so that exploration cannot leave the lane within a second."""
    env = CarFollowingEnv()
    try:
        for steering in (1.0, -1.0):
            env.reset(seed=1)
            env.sim.reset(1, {"ego.v0": 15.0, "front.x0": 200.0})  # the fastest the road allows, nothing ahead
            for _ in range(int(round(1.0 / env.scenario.dt))):
                env.step(np.array([0.0, steering], dtype=np.float32))
            assert 0.05 < abs(env.signals["lat_offset"]) < LANE_MARGIN / 2
    finally:
        env.close()


def test_reward_formulas() -> None:
    following = FollowingReward(v_max=15.0, time_headway=1.5, lane_half_width=1.75, crash_penalty=-300.0)
    assert following(15.0, 100.0, 0.0, False) == 1.0  # at the limit, far behind, centred
    assert following(0.0, 5.0, 0.0, False) == 0.0  # standing still earns nothing
    assert following(10.0, 7.5, 0.0, False) == pytest.approx(10 / 15 - 0.5)  # 0.75 s gap: half the penalty
    assert following(16.5, 100.0, 0.0, False) == pytest.approx(0.0)  # 10% too fast
    assert following(20.0, 100.0, 0.0, False) == -1.0
    assert following(15.0, 100.0, 0.875, False) == pytest.approx(0.75)
    assert following(15.0, 100.0, 0.0, True) == pytest.approx(1.0 - 300.0)
    paper = PaperReward(v_max=15.0)
    assert paper(13.0, 1.0, 0.0, False) == pytest.approx(np.exp(-4.0) + 1.0)
    assert paper(15.01, 1.0, -0.5, True) == pytest.approx(-1.0 + np.exp(-0.5) - 1000.0)
    assert make_reward({}, 300).crash_penalty == -300.0
    with pytest.raises(
        ScenarioError, match=r"unknown option\(s\) headway of reward 'following'; valid options: .*time_headway"
    ):
        make_reward({"headway": 2.0}, 300)
    with pytest.raises(ScenarioError, match="unknown reward kind 'speed'; valid: following, paper"):
        make_reward({"kind": "speed"}, 300)
