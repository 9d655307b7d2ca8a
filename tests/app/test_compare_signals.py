"""A comparison stopped by a signal sent to its driver alone (``kill PID``, a scheduler's stop):
its trainings stop too, each keeping its last checkpoint, and the driver exits at once.

Started as a shell starts a background job (``pomsrl experiment compare ... &``: SIGINT ignored,
so only SIGTERM can stop it), the way long comparisons are run.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from process_waits import wait_while_running
from tiny_run import tiny_config

CONFIG = tiny_config(total_steps=2_000_000, learning_starts=100, checkpoint_every=200, eval_episodes=1)
STOP_WITHIN_S = 120.0
"""Bound of the waits (a run of this budget would take hours, so stopping is what ends it)."""


def _as_a_background_job() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _trainings_of(out: Path) -> list[int]:
    """Processes whose command line names the comparison's folder (its trainings)."""
    pids = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and str(out).encode() in (entry / "cmdline").read_bytes():
                pids.append(int(entry.name))
        except OSError:
            continue
    return pids


def test_sigterm_to_the_driver_stops_its_trainings_with_their_checkpoints(tmp_path: Path) -> None:
    config, out, log = tmp_path / "tiny.toml", tmp_path / "out", tmp_path / "compare.log"
    config.write_text(CONFIG)
    command = [
        sys.executable, "-m", "pomsrl", "experiment", "compare", "--algos", "ddpg", "--seeds", "0,1",
        "--episodes", "1000", "--seeds-per-process", "1", "--jobs", "2", "--baselines", "none",
        "--config", str(config), "--out", str(out),
    ]  # fmt: skip
    with log.open("w") as output:
        driver = subprocess.Popen(
            command, stdout=output, stderr=subprocess.STDOUT, preexec_fn=_as_a_background_job, start_new_session=True
        )
    try:
        checkpoints = [out / "ddpg" / f"seed-{seed}" / "checkpoint.pt" for seed in (0, 1)]
        wait_while_running(
            lambda: all(path.exists() for path in checkpoints),
            "a checkpoint of both runs",
            driver,
            STOP_WITHIN_S,
            output=lambda: ":\n" + log.read_text()[-3000:],
        )
        assert len(set(_trainings_of(out)) - {driver.pid}) >= 2  # both trainings (their supervisors and children)
        os.kill(driver.pid, signal.SIGTERM)  # the driver alone, not its process group
        code = driver.wait(STOP_WITHIN_S)
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
    text = log.read_text()
    assert code == 143, text[-3000:]
    assert text.splitlines()[-1].startswith("pomsrl experiment: stopped by SIGTERM"), text[-3000:]
    deadline = time.monotonic() + 30
    while _trainings_of(out) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _trainings_of(out) == []  # no training goes on without its driver
    for seed in (0, 1):
        run = out / "ddpg" / f"seed-{seed}"
        assert not (run / "done.json").exists()  # stopped, not finished
        assert (run / "checkpoint.pt").exists()
        assert "stopped by SIGTERM" in (out / "ddpg" / f"seed-{seed}.log").read_text()  # a clean stop, resumable
