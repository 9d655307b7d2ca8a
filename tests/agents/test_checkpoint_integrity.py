"""Checkpoints and run folders under damage: flipped bits, missing keys, a torn config, a kill -9
before the first checkpoint, a full disk. Each is refused in one line naming the file, or, where
there is a way on, taken (a run without a checkpoint starts again from step 0)."""

import os
import resource
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import tomli_w
from agent_helpers import CHILD_PYTHONPATH, kill_9_when, metrics_rows, same_rows, tiny

from pomsrl.agents.checkpoint import BEST_NAME, CHECKPOINT_NAME, load_checkpoint, save_checkpoint
from pomsrl.agents.config import config_to_dict
from pomsrl.agents.errors import AgentConfigError, CheckpointError
from pomsrl.agents.pack import manifest_name, member_folder, resume_pack, train_pack
from pomsrl.agents.training import load_agent, resume, train
from pomsrl.app.cli import main


def flip_bits_in_tensors(path: Path, bits: int = 5) -> None:
    """Flip ``bits`` bits inside the largest tensor record of the torch zip at ``path`` (its CRC is left
    stale, as a disk or a copy would leave it: torch.load does not check it)."""
    with zipfile.ZipFile(path) as archive:
        record = max((i for i in archive.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    data = bytearray(path.read_bytes())
    name_length = int.from_bytes(data[record.header_offset + 26 : record.header_offset + 28], "little")
    extra_length = int.from_bytes(data[record.header_offset + 28 : record.header_offset + 30], "little")
    start = record.header_offset + 30 + name_length + extra_length
    for k in range(bits):
        data[start + (k * 977) % record.file_size] ^= 1 << (k % 8)
    path.write_bytes(bytes(data))


def child_config(tmp_path: Path, **sections) -> Path:
    """A tiny config as a TOML file a child process can train (the test env importable there)."""
    values = config_to_dict(tiny(**sections))
    values["env"]["id"] = "agent_helpers:tests/PendulumRho-v0"
    path = tmp_path / "cfg.toml"
    path.write_text(tomli_w.dumps(values))
    return path


def test_flipped_bits_in_a_mid_run_checkpoint_are_refused_naming_the_file(tmp_path, capsys):
    run = tmp_path / "run"
    train(tiny(train={"total_steps": 400}), run)
    flip_bits_in_tensors(run / CHECKPOINT_NAME)
    with pytest.raises(CheckpointError, match=r"checkpoint .*run/checkpoint\.pt is corrupt: its content does not"):
        resume(run)
    assert main(["train", "--resume", str(run)]) == 1
    error = capsys.readouterr().err
    assert "checkpoint.pt is corrupt" in error and "Traceback" not in error and error.count("\n") == 1
    flip_bits_in_tensors(run / BEST_NAME)
    with pytest.raises(CheckpointError, match=r"best\.pt is corrupt"):
        load_agent(run)


def test_flipped_bits_in_a_pack_member_or_its_manifest_are_refused(tmp_path):
    train_pack(tiny(train={"total_steps": 400}), [0, 1], tmp_path)
    member = member_folder(tmp_path, 1) / CHECKPOINT_NAME
    intact = member.read_bytes()
    flip_bits_in_tensors(member)
    with pytest.raises(CheckpointError, match=r"seed-1/checkpoint\.pt is corrupt"):
        resume_pack(tmp_path, [0, 1])
    member.write_bytes(intact)
    manifest = tmp_path / manifest_name([0, 1])
    flip_bits_in_tensors(manifest)
    with pytest.raises(CheckpointError, match=r"pack-0-1\.pt is corrupt"):
        resume_pack(tmp_path, [0, 1])


def test_a_pack_member_of_another_step_is_refused(tmp_path):
    train_pack(tiny(train={"total_steps": 400}), [0, 1], tmp_path)
    member = member_folder(tmp_path, 0)
    payload = load_checkpoint(member)
    payload["counters"]["step"] = 200
    save_checkpoint(member, payload)
    with pytest.raises(CheckpointError, match=r"seed-0/checkpoint\.pt is of step 200, the pack's manifest"):
        resume_pack(tmp_path, [0, 1])


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_checkpoints_follow_the_umask(tmp_path, umask, mode):
    before = os.umask(umask)
    try:
        path = save_checkpoint(tmp_path, {"x": 1})
    finally:
        os.umask(before)
    assert path.stat().st_mode & 0o777 == mode
    assert load_checkpoint(tmp_path)["x"] == 1


def test_a_checkpoint_without_a_key_is_refused_naming_file_and_key(tmp_path, capsys):
    run = tmp_path / "run"
    train(tiny(train={"total_steps": 200}), run)
    payload = load_checkpoint(run)
    del payload["compatibility"]
    save_checkpoint(run, payload)  # a valid digest: written so, not damaged
    with pytest.raises(CheckpointError, match=r"checkpoint .*checkpoint\.pt lacks 'compatibility'"):
        resume(run)
    with pytest.raises(CheckpointError, match=r"checkpoint\.pt lacks 'compatibility'"):
        load_agent(run, "last")
    best = load_checkpoint(run, BEST_NAME)
    del best["actor"]
    save_checkpoint(run, best, BEST_NAME)
    with pytest.raises(CheckpointError, match=r"best\.pt lacks 'actor'"):
        load_agent(run)


@pytest.mark.parametrize("content", [b"algo = \n[[[", b"\xff\xfe\x00a\x00l\x00g", b"seed = -3\n"])
def test_a_corrupt_config_toml_is_refused_naming_the_file(tmp_path, capsys, content):
    run = tmp_path / "run"
    train(tiny(train={"total_steps": 200}), run)
    (run / "config.toml").write_bytes(content)
    with pytest.raises(CheckpointError, match=r"run/config\.toml (is corrupt|is not a usable run config)"):
        resume(run)
    assert main(["train", "--resume", str(run)]) == 1
    error = capsys.readouterr().err
    assert "config.toml" in error and "Traceback" not in error


def test_a_run_killed_before_its_first_checkpoint_resumes_from_step_0(tmp_path, caplog):
    schedule = {"total_steps": 600, "checkpoint_every": 100_000, "eval_every": 200}
    config = child_config(tmp_path, train=schedule)
    killed = tmp_path / "killed"
    kill_9_when(
        ["train", "--config", str(config), "--out", str(killed), "--step-timeout", "0"],
        lambda: (killed / "metrics.jsonl").exists() and len(metrics_rows(killed)) >= 1,
        60,
    )
    assert not (killed / CHECKPOINT_NAME).exists() and (killed / "config.toml").exists()
    with pytest.raises(AgentConfigError, match=r"stopped before its first checkpoint: --resume starts it again"):
        train(tiny(train=schedule), killed)
    (killed / "checkpoint.next-200.pt").write_bytes(b"a pending file of an uncommitted step")
    resumed = resume(killed)
    assert "starting it again from step 0" in caplog.text
    assert not (killed / "checkpoint.next-200.pt").exists()
    reference = train(tiny(train=schedule), tmp_path / "reference")
    assert resumed.steps == reference.steps == 600
    same_rows(metrics_rows(killed), metrics_rows(tmp_path / "reference"))
    for kind in ("eval", "test"):
        assert metrics_rows(killed, kind) == metrics_rows(tmp_path / "reference", kind), kind
    events = list((killed / "tensorboard").iterdir())
    assert len(events) == 1  # the killed process's event file went with its metrics


def test_a_pack_killed_before_its_first_commit_resumes_from_step_0(tmp_path):
    cfg = tiny(train={"total_steps": 400, "checkpoint_every": 100_000})
    train_pack(cfg, [0, 1], tmp_path / "reference")
    for seed in (0, 1):  # what a kill before the first commit leaves: configs, links, metrics, no manifest
        folder = member_folder(tmp_path / "killed", seed)
        folder.mkdir(parents=True)
        for name in ("config.toml", "pack.json", "metrics.jsonl"):
            (folder / name).write_bytes((member_folder(tmp_path / "reference", seed) / name).read_bytes())
        (folder / "checkpoint.next-200.pt").write_bytes(b"uncommitted")
    resume_pack(tmp_path / "killed", [0, 1])
    for seed in (0, 1):
        folder = member_folder(tmp_path / "killed", seed)
        same_rows(metrics_rows(folder), metrics_rows(member_folder(tmp_path / "reference", seed)))
        assert not (folder / "checkpoint.next-200.pt").exists()


def _limited(limit: int):
    def preexec() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG, as on a full disk

    return preexec


@pytest.mark.parametrize("limit", [2_000, 400_000])
def test_training_on_a_full_disk_ends_in_one_line_keeping_what_was_written(tmp_path, limit):
    big_nets = {"actor_hidden": [256, 256], "critic_hidden": [256, 256]}  # a checkpoint over the limit
    config = child_config(tmp_path, agent=big_nets, train={"total_steps": 400, "checkpoint_every": 200})
    run = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": CHILD_PYTHONPATH}
    child = subprocess.run(
        [sys.executable, "-m", "pomsrl", "train", "--config", str(config), "--out", str(run), "--no-progress"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=_limited(limit),
    )
    assert child.returncode == 1, child.stderr
    lines = [line for line in child.stderr.splitlines() if not line.startswith(("WARNING", "INFO"))]
    assert len(lines) == 1 and "Traceback" not in child.stderr, child.stderr
    assert "File too large" in lines[0] or "cannot write checkpoint" in lines[0], lines[0]
    if limit > 300_000:  # far enough to have trained: what it wrote stays
        assert (run / "config.toml").exists() and metrics_rows(run)
