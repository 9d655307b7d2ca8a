"""The training loop for real on Pendulum: smoke runs, determinism, checkpoints, kill -9 resume, errors."""

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
import tomli_w
import torch
from agent_helpers import kill_9_when, metrics_rows, same_rows, tiny

from pomsrl.agents.checkpoint import load_checkpoint
from pomsrl.agents.config import config_to_dict
from pomsrl.agents.errors import CheckpointError, MissingRobustnessError, TrainingDivergedError
from pomsrl.agents.metrics import MetricsLog, training_seconds
from pomsrl.agents.seeding import eval_episode_seed, train_episode_seed
from pomsrl.agents.training import Trainer, resume, train


@pytest.mark.parametrize(
    ("algo", "sections"),
    [
        ("ddpg", {}),
        ("ddpg", {"replay": {"kind": "per"}, "agent": {"noise": "ou"}}),
        ("rrs-sddpg", {}),
        ("rper-sddpg", {}),
        ("rper-sddpg", {"replay": {"priority": "inverse-score", "score_norm": "printed"}}),
        ("pom-sddpg", {"agent": {"history": 3}}),
    ],
    ids=["ddpg", "ddpg-per-ou", "rrs-sddpg", "rper-sddpg", "rper-sddpg-printed", "pom-sddpg"],
)
def test_every_algorithm_trains_and_writes_its_run_folder(tmp_path, algo, sections):
    result = train(tiny(algo, **sections, train={"total_steps": 400}), tmp_path / "run")
    assert result.steps == 400 and result.episodes == 2 and result.updates == 300
    run = tmp_path / "run"
    for name in ("config.toml", "checkpoint.pt", "best.pt", "metrics.jsonl", "train.csv", "eval.csv", "test.csv"):
        assert (run / name).is_file(), name
    assert any((run / "tensorboard").iterdir())
    rows = metrics_rows(run)
    assert [r["episode"] for r in rows] == [0, 1]
    assert np.isfinite(rows[1]["critic_loss"]) and -1e4 < rows[1]["return"] < 0
    assert -1.0 <= rows[1]["rho_mean"] <= 1.0  # robustness of cos(theta) > 0 is cos(theta)
    assert np.isfinite(result.evaluation["return_mean"])
    assert result.evaluation["time_limit"] == result.evaluation["episodes"] == 1  # Pendulum only truncates


def test_same_seed_twice_gives_identical_results(tmp_path):
    cfg = tiny("pom-sddpg", agent={"history": 2}, train={"total_steps": 400})
    a, b = train(cfg, tmp_path / "a"), train(cfg, tmp_path / "b")
    same_rows(metrics_rows(tmp_path / "a"), metrics_rows(tmp_path / "b"))
    assert a.evaluation == b.evaluation
    wa, wb = load_checkpoint(tmp_path / "a")["agent"], load_checkpoint(tmp_path / "b")["agent"]
    for key in wa["actor"]:
        torch.testing.assert_close(wa["actor"][key], wb["actor"][key], rtol=0, atol=0)
    other = train(tiny("pom-sddpg", agent={"history": 2}, train={"total_steps": 400}, seed=1), tmp_path / "c")
    assert other.evaluation != a.evaluation


def _advance(trainer: Trainer, metrics: MetricsLog, steps: int) -> list[dict]:
    rows = []
    while trainer.step < steps:
        rows += trainer.advance(metrics)
    return rows


@pytest.mark.parametrize("n_envs", [1, 3])
def test_checkpoint_mid_episode_continues_identically(tmp_path, n_envs):
    """A checkpoint taken in the middle of episodes, restored: the same transitions, rows and weights."""
    cfg = tiny(
        "rper-sddpg", agent={"input_norm": "warmup"}, replay={"k3": 1.0}, train={"n_envs": n_envs, "gradient_steps": 2}
    )
    first = Trainer(cfg, tmp_path)
    metrics = MetricsLog(tmp_path)
    _advance(first, metrics, 333)  # not a multiple of Pendulum's 200-step episodes
    assert first.running[0].actions and first.updates > 0
    first.checkpoint()
    second = Trainer(cfg, tmp_path)
    second.restore(load_checkpoint(tmp_path))
    assert (second.step, second.updates, second.episodes_started) == (first.step, first.updates, first.episodes_started)
    np.testing.assert_array_equal(first.rolling.stacked(), second.rolling.stacked())
    same_rows(_advance(first, metrics, 900), _advance(second, metrics, 900))
    np.testing.assert_array_equal(first.buffer.storage.states, second.buffer.storage.states)
    for p, q in zip(first.agent.critics.parameters(), second.agent.critics.parameters()):
        torch.testing.assert_close(p, q, rtol=0, atol=0)
    first.close()
    second.close()


def test_warmup_statistics_are_taken_once_as_the_warmup_ends(tmp_path):
    """input_norm = "warmup": as the warm-up ends the agent takes the mean and std of the states
    stored so far (tiled over the h-stack) and keeps them."""
    trainer = Trainer(tiny("pom-sddpg", agent={"history": 3, "input_norm": "warmup"}, train={"n_envs": 2}), tmp_path)
    metrics = MetricsLog(tmp_path)
    while trainer.step <= 100:  # learning_starts
        assert torch.equal(trainer.agent.standardiser.std, torch.ones(9))
        trainer.advance(metrics)
    states = trainer.buffer.storage.written_states()
    assert len(states) == trainer.step + 2  # each lane's first state, then one next state per step
    mean, std = np.tile(states.mean(axis=0), 3), np.tile(states.std(axis=0), 3)
    np.testing.assert_allclose(trainer.agent.standardiser.mean.numpy(), mean, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(trainer.agent.standardiser.std.numpy(), std, rtol=1e-5)
    _advance(trainer, metrics, 200)
    np.testing.assert_allclose(trainer.agent.standardiser.std.numpy(), std, rtol=1e-5)
    trainer.close()


def test_vector_envs_store_each_episode_in_its_own_lane(tmp_path):
    """With 3 environments every stored transition's next state is its own environment's next state."""
    trainer = Trainer(tiny(train={"n_envs": 3}), tmp_path)
    _advance(trainer, MetricsLog(tmp_path), 1350)
    storage = trainer.buffer.storage
    slots = storage.valid_slots()
    batch = storage.gather(slots)
    # Pendulum's state is (cos, sin, angular velocity): consecutive states of one episode obey its dynamics,
    # so cos^2 + sin^2 = 1 holds for every rebuilt state and the angle moves by at most 8 rad/s * 0.05 s.
    np.testing.assert_allclose(batch.observations[:, 0] ** 2 + batch.observations[:, 1] ** 2, 1.0, rtol=1e-5)
    step = np.arctan2(batch.next_observations[:, 1], batch.next_observations[:, 0]) - np.arctan2(
        batch.observations[:, 1], batch.observations[:, 0]
    )
    assert np.abs(np.angle(np.exp(1j * step))).max() <= 8.0 * 0.05 + 1e-5
    assert sorted(r.episode for r in trainer.running) == [6, 7, 8]  # 450 steps each: 2 finished episodes each
    trainer.close()


def test_resume_after_kill_9_equals_the_uninterrupted_run(tmp_path):
    # validations and kept candidates must survive the kill too (the confirmation reads them at the end);
    # a ring smaller than the run and n-step returns, as the shipped config has, so the kill finds
    # a wrapped ring with transitions still pending
    schedule = {"total_steps": 1600, "eval_every": 200, "confirm_candidates": 3, "confirm_episodes": 2}
    replay = {"capacity": 300, "n_step": 3}  # the kill comes after step 400: the ring has wrapped
    values = config_to_dict(tiny("pom-sddpg", agent={"history": 3}, train=schedule, replay=replay))
    values["env"]["id"] = "agent_helpers:tests/PendulumRho-v0"  # importable in the child process
    config = tmp_path / "cfg.toml"
    config.write_text(tomli_w.dumps(values))
    killed = tmp_path / "killed"
    kill_9_when(
        ["train", "--config", str(config), "--out", str(killed)],
        lambda: (killed / "metrics.jsonl").exists() and len(metrics_rows(killed)) >= 3,
        60,
    )
    at_kill = load_checkpoint(killed)["counters"]
    assert 400 <= at_kill["step"] < 1600  # really interrupted, after a checkpoint
    resumed = resume(killed)
    # the training time counts the killed process's part too (a sweep's cost per run)
    assert 0 < at_kill["train_s"] < training_seconds(killed) <= resumed.wall_s
    reference = train(tiny("pom-sddpg", agent={"history": 3}, train=schedule, replay=replay), tmp_path / "reference")
    assert resumed.episodes == reference.episodes == 8
    same_rows(metrics_rows(killed), metrics_rows(tmp_path / "reference"))
    assert [r["episode"] for r in metrics_rows(killed)] == list(range(8))
    for kind in ("eval", "confirm", "test"):
        assert metrics_rows(killed, kind) == metrics_rows(tmp_path / "reference", kind), kind
    assert [row["step"] for row in metrics_rows(killed, "eval")] == list(range(200, 1601, 200))  # each once
    assert len(metrics_rows(killed, "confirm")) == 3
    assert resumed.evaluation == reference.evaluation


def test_nan_loss_stops_and_keeps_the_last_good_checkpoint(tmp_path):
    cfg = tiny(env={"id": "tests/PendulumRho-v0", "kwargs": {"nan_after": 300}})
    with pytest.raises(
        TrainingDivergedError, match=r"non-finite loss at update \d+ \(step 30\d\).*last good checkpoint"
    ):
        train(cfg, tmp_path / "run")
    kept = load_checkpoint(tmp_path / "run")
    assert kept["counters"]["step"] == 200
    assert all(torch.isfinite(v).all() for v in kept["agent"]["critics"].values())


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
    (row,) = _advance(trainer, MetricsLog(tmp_path), 200)
    stored = trainer.buffer.storage.actions[trainer.buffer.storage.valid_slots()]
    assert np.abs(stored).max() <= 0.5
    assert 0 < row["shield_interventions"] <= 200  # warm-up actions are uniform in [-1, 1]
    assert trainer.shield_interventions == row["shield_interventions"]


def test_evaluation_seeds_are_fixed_and_separate_from_training(tmp_path):
    train_seeds = {train_episode_seed(0, i) for i in range(1000)}
    eval_seeds = {eval_episode_seed(1_000_000, j) for j in range(1000)}
    assert not train_seeds & eval_seeds
    trainer = Trainer(tiny(train={"eval_episodes": 2, "n_envs": 2}), tmp_path)
    test, validation = trainer.evaluate()[0], trainer.evaluate(seed=trainer.cfg.train.validation_seed)[0]
    assert trainer.evaluate()[0] == test and validation != test
    single = Trainer(tiny(train={"eval_episodes": 2}), tmp_path)
    # Which environment runs an episode does not matter; only the batched forward pass rounds otherwise.
    assert [r["return"] for r in single.evaluate()[0]] == pytest.approx([r["return"] for r in test], rel=1e-7)
    trainer.close()
    single.close()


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
    out = capsys.readouterr().out
    assert "1 episodes, 200 steps" in out and "time limit 1, collisions 0, off-road 0" in out
    assert main(["evaluate", str(run), "--episodes", "2"]) == 0
    evaluation = json.loads((run / "evaluation.json").read_text())
    assert evaluation["policy"] == "best"
    assert evaluation["summary"]["episodes"] == 2 and -1 <= evaluation["summary"]["rho_mean"] <= 1
    assert main(["evaluate", str(run), "--episodes", "2", "--last"]) == 0
    assert json.loads((run / "evaluation.json").read_text())["policy"] == "last"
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


def test_a_checkpoint_that_would_run_code_is_refused_and_nothing_runs(tmp_path):
    """A crafted checkpoint.pt (a pickle whose object is os.system) must not execute on evaluate/resume."""
    train(tiny(train={"total_steps": 200}), tmp_path / "run")
    marker = tmp_path / "pwned"

    class Exploit:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    torch.save({"format": 2, "payload": Exploit()}, tmp_path / "run" / "checkpoint.pt")
    with pytest.raises(
        CheckpointError,
        match=r"was refused: it asks to build objects other than tensors and plain data \(it names posix.system\)",
    ):
        resume(tmp_path / "run")
    assert not marker.exists()
    (tmp_path / "run" / "best.pt").write_bytes((tmp_path / "run" / "checkpoint.pt").read_bytes())
    with pytest.raises(CheckpointError, match="was refused"):
        load_checkpoint(tmp_path / "run", "best.pt")
    assert not marker.exists()


def test_checkpoints_keep_numpy_state_exactly(tmp_path):
    from pomsrl.agents.checkpoint import from_plain, to_plain

    state = {"a": np.arange(5, dtype=np.uint32), "b": (np.float64(1.5), [np.zeros((2, 3), dtype=bool)]), "c": None}
    back = from_plain(torch.load(_saved(tmp_path, to_plain(state)), weights_only=True))
    np.testing.assert_array_equal(back["a"], state["a"])
    assert back["a"].dtype == np.uint32 and back["b"][0] == 1.5 and back["b"][1][0].dtype == bool
    assert isinstance(back["b"], tuple) and back["c"] is None


def _saved(folder: Path, value) -> Path:
    path = folder / "state.pt"
    torch.save(value, path)
    return path
