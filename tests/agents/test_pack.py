"""Packs: K seeds of one config trained in one process, each run in a folder like a single run's.

Real training on Pendulum (tests/PendulumRho-v0, which reports a robustness), as in
test_training.py; the oracle for a resumed pack is the same pack trained without interruption.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import tomli_w
from agent_helpers import kill_9_when, metrics_rows, same_rows, tiny

from pomsrl.agents.checkpoint import BEST_NAME, CHECKPOINT_NAME, load_checkpoint, save_checkpoint
from pomsrl.agents.config import config_to_dict
from pomsrl.agents.errors import AgentConfigError
from pomsrl.agents.pack import manifest_name, member_folder, pack_of, resume_pack, settle_commit, train_pack
from pomsrl.agents.training import load_agent, train
from pomsrl.app.experiments.compare import task_packs


def test_a_pack_writes_one_run_folder_per_seed_as_a_single_run_does(tmp_path: Path) -> None:
    cfg = tiny("pom-sddpg", agent={"history": 3}, train={"eval_every": 200})
    results = train_pack(cfg, [3, 5], tmp_path / "pack")
    single = train(replace(cfg, seed=3), tmp_path / "single")
    files = {path.name for path in (tmp_path / "single").iterdir()}
    for seed, result in zip([3, 5], results):
        folder = member_folder(tmp_path / "pack", seed)
        assert result.run_dir == folder and result.steps == single.steps and result.episodes == single.episodes
        assert {path.name for path in folder.iterdir()} == files | {"pack.json"}
        assert load_checkpoint(folder)["counters"]["step"] == single.steps
        trainer = load_agent(folder)  # best.pt loads into a plain single-run Trainer
        trainer.close()
        assert load_checkpoint(folder, BEST_NAME)["config"]["seed"] == seed
    assert (tmp_path / "pack" / manifest_name([3, 5])).is_file()
    assert results[0].evaluation != results[1].evaluation  # two seeds, two runs
    assert pack_of(member_folder(tmp_path / "pack", 5)) == ((tmp_path / "pack").resolve(), [3, 5])


def test_resume_after_kill_9_of_a_pack_equals_the_uninterrupted_pack(tmp_path: Path) -> None:
    schedule = {"total_steps": 1600, "eval_every": 200, "confirm_candidates": 3, "confirm_episodes": 2}
    cfg = tiny("pom-sddpg", agent={"history": 3}, train=schedule)
    values = config_to_dict(cfg)
    values["env"]["id"] = "agent_helpers:tests/PendulumRho-v0"  # importable in the child process
    config = tmp_path / "cfg.toml"
    config.write_text(tomli_w.dumps(values))
    killed = tmp_path / "killed"
    kill_9_when(
        ["train", "--config", str(config), "--seeds", "0,1", "--out", str(killed)],
        lambda: (killed / "seed-1" / "metrics.jsonl").exists() and len(metrics_rows(killed / "seed-1")) >= 3,
        120,
    )
    committed = load_checkpoint(killed, manifest_name([0, 1]))["step"]
    assert 400 <= committed < 1600  # really interrupted, after a commit
    resumed = resume_pack(killed.resolve(), [0, 1])
    reference = train_pack(replace(cfg, env=replace(cfg.env, id=values["env"]["id"])), [0, 1], tmp_path / "reference")
    for seed, after, before in zip([0, 1], resumed, reference):
        assert after.evaluation == before.evaluation
        for kind in ("train", "eval", "confirm", "test"):
            reference_rows = metrics_rows(tmp_path / "reference" / f"seed-{seed}", kind)
            same_rows(metrics_rows(killed / f"seed-{seed}", kind), reference_rows)
        assert [r["episode"] for r in metrics_rows(killed / f"seed-{seed}")] == list(range(8))


def test_a_torn_commit_is_finished_or_dropped_on_resume(tmp_path: Path) -> None:
    for step in (400, 600):
        save_checkpoint(tmp_path, {"step": step}, name=f"checkpoint.next-{step}.pt")
    save_checkpoint(tmp_path, {"step": 200}, name=CHECKPOINT_NAME)
    settle_commit(tmp_path, 400)  # the manifest says 400: its file is renamed, 600's was never committed
    assert load_checkpoint(tmp_path)["step"] == 400
    assert sorted(path.name for path in tmp_path.iterdir()) == [CHECKPOINT_NAME]


def test_a_pack_takes_configs_that_differ_in_the_seed_only(tmp_path: Path) -> None:
    with pytest.raises(AgentConfigError, match="each seed once"):
        train_pack(tiny(), [1, 1], tmp_path / "twice")
    train_pack(tiny(), [0], tmp_path / "taken")
    with pytest.raises(AgentConfigError, match="already hold"):
        train_pack(tiny(), [0], tmp_path / "taken")


def test_compare_keeps_a_started_pack_together_whatever_the_pack_size_now(tmp_path: Path) -> None:
    import json

    for seed in (2, 3):
        folder = tmp_path / "ddpg" / f"seed-{seed}"
        folder.mkdir(parents=True)
        (folder / "pack.json").write_text(json.dumps({"manifest": "../pack-2-3.pt", "seeds": [2, 3]}))
    assert task_packs(tmp_path, "ddpg", [0, 1, 2, 3, 4, 5], 3) == [[2, 3], [0, 1, 4], [5]]
    assert task_packs(tmp_path, "ddpg", [0, 1, 4], 1) == [[0], [1], [4]]


def test_a_pack_without_a_committed_checkpoint_says_what_to_do(tmp_path: Path) -> None:
    from pomsrl.agents.errors import CheckpointError

    for seed in (0, 1):
        member_folder(tmp_path, seed).mkdir()
    with pytest.raises(CheckpointError, match=r"holds no pack-0-1\.pt: .* remove its seed folders and train again"):
        resume_pack(tmp_path, [0, 1])
