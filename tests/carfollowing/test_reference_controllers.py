"""The reference controllers: the MPC keeps the safe distances, the oracle is an upper reference."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pomsrl.agents.evaluation import eval_episode_seed, evaluate_policy, summarise
from pomsrl.carfollowing.baselines import baseline_policy
from pomsrl.carfollowing.env import CarFollowingEnv
from pomsrl.carfollowing.mpc import make_mpc
from pomsrl.carfollowing.safety import signal_function

EVAL_SEED = 1_000_000


@pytest.fixture(scope="module")
def envs() -> list[CarFollowingEnv]:
    made = [CarFollowingEnv(), CarFollowingEnv()]
    yield made
    for env in made:
        env.close()


def test_mpc_keeps_d_f_above_d_f_safe_at_every_step_on_the_default_scenario(envs) -> None:
    env = envs[0]
    d_f_safe = signal_function(env.safe_distance_params, "d_f_safe", env.config.safe_distance)
    mpc = make_mpc(env)
    margins = []
    for episode in range(2):
        env.reset(seed=eval_episode_seed(EVAL_SEED, episode))
        mpc.reset()
        for _ in range(env.scenario.steps):
            signals = env.signals
            action = mpc.act(signals)
            _, _, terminated, truncated, _ = env.step(np.array([a.normalise(action[a.name]) for a in env.actions]))
            after = env.signals
            margins.append(after["d_f"] - float(d_f_safe(after["v"], after["v_f"])))
            assert not terminated
            if truncated:
                break
    assert min(margins) >= 0.0
    summary = mpc.problem.stats.summary()
    assert summary["unconverged_used_fallback"] == 0


def test_mpc_is_safe_on_held_out_episodes_of_the_default_scenario(envs) -> None:
    policy = baseline_policy("mpc", envs[0])
    rows = evaluate_policy(envs, policy, history=1, episodes=2, eval_seed=EVAL_SEED)
    summary = summarise(rows)
    assert summary["collisions"] == 0 and summary["violating_episodes"] == 0
    assert all(row["ended_by"] == "time_limit" for row in rows)


@pytest.mark.parametrize("scenario", ["car_following", "tailgater"])
def test_oracle_scores_at_least_idm_without_a_crash_on_held_out_episodes(scenario: str) -> None:
    made = [CarFollowingEnv(scenario=scenario)]
    try:
        idm = summarise(
            evaluate_policy(made, baseline_policy("idm", made[0]), history=1, episodes=2, eval_seed=EVAL_SEED)
        )
        oracle_rows = evaluate_policy(
            made, baseline_policy("oracle", made[0]), history=1, episodes=2, eval_seed=EVAL_SEED
        )
    finally:
        made[0].close()
    oracle = summarise(oracle_rows)
    assert oracle["collisions"] == 0 and oracle["off_road"] == 0
    assert all(row["ended_by"] == "time_limit" for row in oracle_rows)
    assert oracle["return_mean"] >= idm["return_mean"]


def test_evaluate_without_a_policy_scores_the_baselines_and_their_clauses(tmp_path: Path) -> None:
    from pomsrl.app.cli import main

    assert main(["evaluate", "--baseline", "idm,stop", "--episodes", "2", "--clauses", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "evaluation.json").read_text())
    assert results["baseline_idm"]["violating_episodes"] == 0.0
    assert results["baseline_stop"]["episodes"] == 2.0
    for record in results["clauses"].values():
        assert sum(item["share"] for item in record["clauses"]) == pytest.approx(1.0)
        assert record["samples"] == 2 * 301


def test_evaluate_runs_the_listed_held_out_episodes(tmp_path: Path) -> None:
    from pomsrl.app.cli import main

    assert main(["evaluate", "--baseline", "stop", "--seeds", "3,5", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "evaluation.json").read_text())
    assert results["episodes_evaluated"] == [3, 5]
