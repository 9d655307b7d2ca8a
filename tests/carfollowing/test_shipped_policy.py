"""The shipped trained policy drives: safely, on held-out seeds, close to the IDM controller.

``carfollowing/policies/pom-sddpg`` is the best policy of a ``pomsrl train --algo pom-sddpg
--config car_following`` run (docs/agents.md says which seed and how to reproduce it); the
README's main command lets it drive the demo. It must keep driving: a retrained policy, a
changed scenario or reward that breaks it fails here.
"""

from __future__ import annotations

import json
import subprocess
import sys

from pomsrl.agents.evaluation import evaluate_policy, summarise
from pomsrl.agents.training import load_agent
from pomsrl.carfollowing.baselines import baseline_policy
from pomsrl.carfollowing.defaults import policy_folder

EPISODES = 8


def test_the_shipped_policy_drives_without_crash_or_violation_near_the_idm_return() -> None:
    trainer = load_agent(policy_folder("pom-sddpg"))
    try:
        envs = trainer.evaluation_envs(EPISODES)
        seed = trainer.cfg.train.eval_seed  # the held-out test seeds
        agent = summarise(
            evaluate_policy(envs, trainer.agent.act, history=trainer.history, episodes=EPISODES, eval_seed=seed)
        )
        idm = summarise(
            evaluate_policy(
                envs, baseline_policy("idm", envs[0].unwrapped), history=1, episodes=EPISODES, eval_seed=seed
            )
        )
        stop = summarise(
            evaluate_policy(
                envs, baseline_policy("stop", envs[0].unwrapped), history=1, episodes=EPISODES, eval_seed=seed
            )
        )
    finally:
        trainer.close()
    assert agent["time_limit"] == EPISODES  # no collision, no off-road, no failure
    assert agent["violation_rate"] <= idm["violation_rate"] + 0.05
    assert agent["return_mean"] >= 0.95 * idm["return_mean"]
    assert agent["return_mean"] > stop["return_mean"] + 100


def test_the_demo_with_the_shipped_policy_ends_every_episode_by_the_time_limit(tmp_path) -> None:
    out = tmp_path / "demo"
    done = subprocess.run(
        [sys.executable, "-m", "pomsrl", "demo", "--agent", "pom-sddpg", "--episodes", "2", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert [episode["ended_by"] for episode in summary["episodes"]] == ["time_limit", "time_limit"]
    assert all(episode["steps"] == 300 for episode in summary["episodes"])
