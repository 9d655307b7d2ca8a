"""The training loop for real on Pendulum: smoke runs, determinism, checkpoints, kill -9 resume, errors."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import tomli_w
import torch
from agent_helpers import same_rows, tiny

from pomsrl.agents.checkpoint import load_checkpoint
from pomsrl.agents.config import config_to_dict
from pomsrl.agents.errors import CheckpointError, MissingRobustnessError, TrainingDivergedError
from pomsrl.agents.seeding import eval_episode_seed, train_episode_seed
from pomsrl.agents.training import Trainer, resume, train

REPO = Path(__file__).resolve().parents[2]
HELPERS = Path(__file__).resolve().parent


def _rows(run_dir: Path, kind: str = "train"):
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in row.items() if k != "kind"} for row in rows if row["kind"] == kind]


@pytest.mark.parametrize(
    ("algo", "sections"),
    [
        ("ddpg", {}),
        ("ddpg", {"replay": {"kind": "per"}, "agent": {"noise": "ou"}}),
        ("rrs-sddpg", {}),
        ("rper-sddpg", {}),
        ("rper-sddpg", {"replay": {"priority": "inverse-score", "reward_norm": "printed"}}),
        ("pom-sddpg", {"agent": {"history": 3}}),
    ],
    ids=["ddpg", "ddpg-per-ou", "rrs-sddpg", "rper-sddpg", "rper-sddpg-printed", "pom-sddpg"],
)
def test_every_algorithm_trains_and_writes_its_run_folder(tmp_path, algo, sections):
    result = train(tiny(algo, **sections, train={"total_steps": 400}), tmp_path / "run")
    assert result.steps == 400 and result.episodes == 2 and result.updates == 300
    run = tmp_path / "run"
    for name in ("config.toml", "checkpoint.pt", "metrics.jsonl", "train.csv", "eval.csv"):
        assert (run / name).is_file(), name
    assert any((run / "tensorboard").iterdir())
    rows = _rows(run)
    assert [r["episode"] for r in rows] == [0, 1]
    assert np.isfinite(rows[1]["critic_loss"]) and -1e4 < rows[1]["return"] < 0
    assert -1.0 <= rows[1]["rho_mean"] <= 1.0  # robustness of cos(theta) > 0 is cos(theta)
    assert np.isfinite(result.evaluation["return_mean"])


def test_same_seed_twice_gives_identical_results(tmp_path):
    cfg = tiny("pom-sddpg", agent={"history": 2}, train={"total_steps": 400})
    a, b = train(cfg, tmp_path / "a"), train(cfg, tmp_path / "b")
    same_rows(_rows(tmp_path / "a"), _rows(tmp_path / "b"))
    assert a.evaluation == b.evaluation
    wa, wb = load_checkpoint(tmp_path / "a")["agent"], load_checkpoint(tmp_path / "b")["agent"]
    for key in wa["actor"]:
        torch.testing.assert_close(wa["actor"][key], wb["actor"][key], rtol=0, atol=0)
    other = train(tiny("pom-sddpg", agent={"history": 2}, train={"total_steps": 400}, seed=1), tmp_path / "c")
    assert other.evaluation != a.evaluation


def test_checkpoint_round_trip_continues_identically(tmp_path):
    cfg = tiny("rper-sddpg", replay={"k3": 1.0})
    first = Trainer(cfg, tmp_path)
    for _ in range(2):
        first.run_episode()
    first.checkpoint()
    second = Trainer(cfg, tmp_path)
    second.restore(load_checkpoint(tmp_path))
    assert (second.episode, second.step, second.updates) == (first.episode, first.step, first.updates)
    saved, restored = first.buffer.state_dict(), second.buffer.state_dict()
    np.testing.assert_array_equal(saved["storage"]["states"], restored["storage"]["states"])
    np.testing.assert_array_equal(saved["order_slots"], restored["order_slots"])
    same_rows([first.run_episode()], [second.run_episode()])
    for p, q in zip(first.agent.critic.parameters(), second.agent.critic.parameters()):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_resume_after_kill_9_equals_the_uninterrupted_run(tmp_path):
    values = config_to_dict(tiny("pom-sddpg", agent={"history": 3}, train={"total_steps": 1600}))
    values["env"]["id"] = "agent_helpers:tests/PendulumRho-v0"  # importable in the child process
    config = tmp_path / "cfg.toml"
    config.write_text(tomli_w.dumps(values))
    killed = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HELPERS), str(REPO)])}
    child = subprocess.Popen(
        [sys.executable, "-m", "pomsrl", "train", "--config", str(config), "--out", str(killed)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 60
        while not ((killed / "metrics.jsonl").exists() and len(_rows(killed)) >= 3):
            assert child.poll() is None, f"training ended before it could be killed: {child.stderr.read()}"
            assert time.monotonic() < deadline, "training made no progress in 60 s"
            time.sleep(0.02)
        child.send_signal(signal.SIGKILL)
        assert child.wait(10) == -signal.SIGKILL
    finally:
        child.kill()
    at_kill = load_checkpoint(killed)["counters"]["episode"]
    assert 2 <= at_kill < 8  # lost at most the episode in progress, and really interrupted
    resumed = resume(killed)
    reference = train(tiny("pom-sddpg", agent={"history": 3}, train={"total_steps": 1600}), tmp_path / "reference")
    assert resumed.episodes == reference.episodes == 8
    same_rows(_rows(killed), _rows(tmp_path / "reference"))
    assert [r["episode"] for r in _rows(killed)] == list(range(8))
    assert resumed.evaluation == reference.evaluation


def test_nan_loss_stops_and_keeps_the_last_good_checkpoint(tmp_path):
    cfg = tiny(env={"id": "tests/PendulumRho-v0", "kwargs": {"nan_after": 300}})
    with pytest.raises(
        TrainingDivergedError, match=r"non-finite loss at update \d+ \(episode 1, step 300\).*last good checkpoint"
    ):
        train(cfg, tmp_path / "run")
    kept = load_checkpoint(tmp_path / "run")
    assert kept["counters"]["episode"] == 1
    assert all(torch.isfinite(v).all() for v in kept["agent"]["critic"].values())


def test_incompatible_checkpoint_is_refused(tmp_path):
    train(tiny(train={"total_steps": 200}), tmp_path / "run")
    other = Trainer(tiny(agent={"actor_hidden": [8]}), tmp_path / "run")
    with pytest.raises(CheckpointError, match=r"actor_hidden: checkpoint has \[16, 16\], this run \[8\]"):
        other.restore(load_checkpoint(tmp_path / "run"))
    (tmp_path / "run" / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="corrupt"):
        resume(tmp_path / "run")


def test_missing_robustness_is_refused_when_needed(tmp_path):
    with pytest.raises(MissingRobustnessError, match=r"reports no info\['rho'\]"):
        train(tiny("rrs-sddpg", env={"id": "Pendulum-v1"}), tmp_path / "run")
    result = train(
        tiny("rper-sddpg", env={"id": "Pendulum-v1"}, replay={"k3": 0.0}, train={"total_steps": 200}), tmp_path / "ok"
    )
    assert result.steps == 200


def test_shield_interventions_are_counted_and_enforced(tmp_path):
    def clamp(observation, action):
        return np.clip(action, -0.5, 0.5)

    trainer = Trainer(tiny(train={"total_steps": 200}), tmp_path)
    trainer.shield = clamp
    row = trainer.run_episode()
    stored = trainer.buffer.storage.actions[trainer.buffer.storage.valid_slots()]
    assert np.abs(stored).max() <= 0.5
    assert 0 < row["shield_interventions"] <= 200  # warm-up actions are uniform in [-1, 1]
    assert trainer.shield_interventions == row["shield_interventions"]


def test_evaluation_seeds_are_fixed_and_separate_from_training(tmp_path):
    train_seeds = {train_episode_seed(0, i) for i in range(1000)}
    eval_seeds = {eval_episode_seed(1_000_000, j) for j in range(1000)}
    assert not train_seeds & eval_seeds
    trainer = Trainer(tiny(train={"eval_episodes": 2}), tmp_path)
    assert trainer.evaluate()[0] == trainer.evaluate()[0]


def test_a_second_train_into_the_same_folder_is_refused(tmp_path):
    train(tiny(train={"total_steps": 200}), tmp_path / "run")
    with pytest.raises(Exception, match="already holds a run"):
        train(tiny(train={"total_steps": 200}), tmp_path / "run")


def test_cli_trains_and_evaluates_with_plots(tmp_path, capsys):
    from pomsrl.app.cli import main

    values = config_to_dict(tiny("rrs-sddpg", train={"total_steps": 200}))
    config = tmp_path / "cfg.toml"
    config.write_text(tomli_w.dumps(values))
    run = tmp_path / "run"
    assert main(["train", "--config", str(config), "--out", str(run), "--seed", "4", "--no-progress"]) == 0
    assert "1 episodes, 200 steps" in capsys.readouterr().out
    assert main(["evaluate", str(run), "--episodes", "2"]) == 0
    summary = json.loads((run / "evaluation.json").read_text())["summary"]
    assert summary["episodes"] == 2 and -1 <= summary["rho_mean"] <= 1
    assert (run / "evaluation.png").stat().st_size > 10_000


def test_shaped_training_survives_steps_without_robustness(tmp_path):
    cfg = tiny("rrs-sddpg", env={"id": "tests/PendulumRho-v0", "kwargs": {"nan_rho_every": 7}})
    result = train(cfg, tmp_path / "run")
    assert result.steps >= 600 and math.isfinite(result.evaluation["return_mean"])


def test_a_nan_rho_is_a_step_without_robustness():
    from pomsrl.agents.episode import read_rho

    assert read_rho({"rho": float("nan")}, "rho", True, "env") is None
    assert read_rho({"rho": 0.25}, "rho", True, "env") == 0.25
    assert read_rho({}, "rho", False, "env") is None
    with pytest.raises(MissingRobustnessError):
        read_rho({}, "rho", True, "env")
