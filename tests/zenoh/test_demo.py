"""``pomsrl demo``: three processes, a short session, files written, every service stopped."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np

from pomsrl.carfollowing.env import CarFollowingEnv


def test_demo_writes_its_results_and_stops_the_services(tmp_path):
    out = tmp_path / "demo"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pomsrl",
            "demo",
            "--out",
            str(out),
            "--episodes",
            "2",
            "--policy",
            "random",
            "--seed",
            "5",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "services stopped: cosim exit 0, monitor exit 0" in done.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["error"] is None and len(summary["episodes"]) == 2
    assert all(s["exit_code"] == 0 and s["stop_s"] is not None for s in summary["services"].values())
    assert {"config.toml", "episodes.csv", "steps.csv", "logs"} <= {p.name for p in out.iterdir()}
    assert "monitor" in (out / "logs" / "monitor.log").read_text()
    with open(out / "steps.csv") as f:
        steps = list(csv.DictReader(f))
    assert len(steps) == sum(e["steps"] for e in summary["episodes"])
    # replaying the recorded actions in-process gives the recorded rewards and robustness
    env = CarFollowingEnv()
    try:
        for episode in summary["episodes"]:
            env.reset(seed=episode["seed"])
            rows = [r for r in steps if int(r["episode"]) == episode["episode"]]
            for row in rows:
                action = np.array([float(row["acceleration"]), float(row["steering"])], dtype=np.float32)
                _, reward, _, _, info = env.step(action)
                assert (reward, info["rho"]) == (float(row["reward"]), float(row["rho"]))
    finally:
        env.close()


def test_demo_drives_the_ego_with_a_trained_agent(tmp_path):
    """A (tiny) trained run's deterministic policy acts over the three processes, as in-process."""
    from pomsrl.agents.config import config_from_dict
    from pomsrl.agents.history import RollingHistory
    from pomsrl.agents.training import load_agent, train

    cfg = config_from_dict(
        {
            "env": {"id": "pomsrl.carfollowing:pomsrl/CarFollowing-v0"},
            "agent": {"actor_hidden": [8], "critic_hidden": [8], "batch_size": 16, "history": 3},
            "train": {"total_steps": 300, "learning_starts": 200, "eval_episodes": 1, "progress": False},
            "replay": {"kind": "rper"},
            "eta": 0.5,
        },
        "pom-sddpg",
        0,
    )
    train(cfg, tmp_path / "run")
    out = tmp_path / "demo"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pomsrl",
            "demo",
            "--out",
            str(out),
            "--episodes",
            "1",
            "--agent",
            str(tmp_path / "run"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    with open(out / "steps.csv") as f:
        recorded = [
            np.array([float(r["acceleration"]), float(r["steering"])], dtype=np.float32) for r in csv.DictReader(f)
        ]
    trainer = load_agent(tmp_path / "run")  # the best policy, as the demo drives it
    env = trainer.envs.envs[0].unwrapped
    history = RollingHistory(env.observation_space.shape, 3)
    observation, _ = env.reset(seed=0)
    history.reset(0, observation)
    for action in recorded:
        np.testing.assert_array_equal(
            np.clip(trainer.agent.act(history.stacked()), -1, 1)[0].astype(np.float32), action
        )
        observation, *_ = env.step(action)
        history.push(observation[None])
    trainer.close()


def test_demo_refuses_the_agent_policy_without_a_run(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "pomsrl", "demo", "--out", str(tmp_path), "--policy", "agent"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 1 and "needs --agent RUN_DIR" in done.stderr


def test_demo_applies_the_runs_shield(tmp_path):
    from pomsrl.agents.config import config_from_dict
    from pomsrl.agents.training import train
    from pomsrl.app.demo import _load_trained
    from pomsrl.carfollowing.shield import CarFollowingShield

    cfg = config_from_dict(
        {
            "env": {"id": "pomsrl.carfollowing:pomsrl/CarFollowing-v0"},
            "agent": {"actor_hidden": [8], "critic_hidden": [8], "batch_size": 16},
            "train": {
                "total_steps": 200,
                "learning_starts": 200,
                "eval_episodes": 1,
                "progress": False,
                "shield": "car-following",
            },
        },
        "ddpg",
        0,
    )
    train(cfg, tmp_path / "run")
    assert isinstance(_load_trained(tmp_path / "run").shield, CarFollowingShield)


def test_every_hazardous_scenario_demos_over_zenoh_as_it_runs_in_process(tmp_path):
    """``--scenario tailgater``: the cosim process runs that scenario, so IDM is rear-ended as in
    process (the same episode stepped by the in-process environment ends the same way)."""
    from pomsrl.app.cli import main
    from pomsrl.carfollowing.baselines import baseline_policy
    from pomsrl.carfollowing.env import CarFollowingConfig

    out = tmp_path / "demo"
    assert main(["demo", "--scenario", "tailgater", "--episodes", "1", "--out", str(out)]) == 0
    (episode,) = json.loads((out / "summary.json").read_text())["episodes"]
    env = CarFollowingEnv(CarFollowingConfig(scenario="tailgater"))
    try:
        policy = baseline_policy("idm", env)
        observation, _ = env.reset(seed=episode["seed"])
        steps, ended = 0, False
        while not ended and steps < 300:
            observation, _, terminated, truncated, info = env.step(policy(observation[None])[0])
            steps, ended = steps + 1, terminated or truncated
    finally:
        env.close()
    assert episode["ended_by"] == info["terminated_by"] == "collision_rear" and episode["steps"] == steps
