"""One writer per folder: a second comparison or training started on a folder that another process
writes is refused before it changes anything, and a holder that dies leaves no claim behind.

Two comparisons on one ``--out`` used to run side by side: each restarted the other's packs that
had no checkpoint yet, and one pack failed with its metrics file deleted under it.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from folder_holders import start_holder
from process_waits import wait_while_running
from tiny_run import tiny_config

from pomsrl.folder_claim import CLAIM_NAME, FolderInUseError, claim_folder

WAIT_S = 120.0
"""Bound of every wait for another process."""


def _pomsrl(*arguments: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pomsrl", *arguments], capture_output=True, text=True, timeout=WAIT_S, check=False
    )


def test_a_folder_held_by_another_process_is_refused_until_that_process_dies(tmp_path: Path) -> None:
    folder = tmp_path / "run"
    holder = start_holder(folder, "a test holder", then=f"time.sleep({WAIT_S})", within_s=WAIT_S)
    try:
        expected = rf"{re.escape(str(folder))} is in use.*pid {holder.pid}, a test holder.*kill {holder.pid}:"
        with pytest.raises(FolderInUseError, match=expected):
            claim_folder(folder, "a second writer", patience_s=0.2)
        holder.send_signal(signal.SIGKILL)  # no chance to clean up: the kernel drops its lock
        holder.wait(WAIT_S)
    finally:
        holder.kill()
    with claim_folder(folder, "a second writer"):
        assert (folder / CLAIM_NAME).read_text() == f"{os.getpid()}, a second writer\n"
        with pytest.raises(FolderInUseError):  # the claim excludes this process's own second writer too
            claim_folder(folder, "a third writer", patience_s=0)
    claim_folder(folder, "after the release").release()


def test_a_holder_on_its_way_out_is_waited_for(tmp_path: Path) -> None:
    """A killed command's supervised training dies a moment after it: a resume typed (or a task
    retried) right then gets the folder once that training is gone, not a refusal."""
    folder = tmp_path / "run"
    holder = start_holder(folder, "a test holder", then="time.sleep(0.5)", within_s=WAIT_S)
    try:
        assert holder.poll() is None  # still holding it as the second claim starts
        with claim_folder(folder, "the resume", patience_s=WAIT_S):
            assert (folder / CLAIM_NAME).read_text() == f"{os.getpid()}, the resume\n"
        assert holder.wait(WAIT_S) == 0  # the holder ended on its own, after its 0.5 s
    finally:
        holder.kill()


def test_a_second_comparison_or_training_on_a_folder_in_use_is_refused(tmp_path: Path) -> None:
    config, out, log = tmp_path / "tiny.toml", tmp_path / "out", tmp_path / "compare.log"
    config.write_text(tiny_config(total_steps=2_000_000, learning_starts=100, checkpoint_every=200, eval_episodes=1))
    compare = ["experiment", "compare", "--algos", "ddpg", "--seeds", "1", "--episodes", "1000", "--jobs", "1"]
    compare += ["--baselines", "none", "--config", str(config), "--out", str(out)]
    with log.open("w") as output:
        driver = subprocess.Popen([sys.executable, "-m", "pomsrl", *compare], stdout=output, stderr=subprocess.STDOUT)
    run = out / "ddpg" / "seed-0"
    try:
        wait_while_running(lambda: (run / "checkpoint.pt").exists(), "the first checkpoint", driver, WAIT_S)
        second = _pomsrl(*compare)
        assert second.returncode == 1, second.stderr
        assert f"{out} is in use" in second.stderr and f"pid {driver.pid}, pomsrl experiment compare" in second.stderr
        training_pid = int((run / CLAIM_NAME).read_text().split(",")[0])
        assert training_pid != driver.pid  # the driver's training process holds the run folder
        by_hand = _pomsrl("train", "--resume", str(run))
        assert by_hand.returncode == 1, by_hand.stderr
        assert f"{run} is in use" in by_hand.stderr and f"pid {training_pid}, pomsrl training" in by_hand.stderr
        rows = (run / "metrics.jsonl").read_text().count("\n")
        wait_while_running(
            lambda: (run / "metrics.jsonl").read_text().count("\n") > rows, "the training to go on", driver, WAIT_S
        )
        assert "error" not in log.read_text()
    finally:
        driver.send_signal(signal.SIGTERM)  # keeps the last checkpoint, as Ctrl-C would
        assert driver.wait(WAIT_S) == 128 + signal.SIGTERM, log.read_text()[-3000:]
