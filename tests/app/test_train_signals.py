"""``pomsrl train`` ended by a signal says so in one line and leaves no extracted FMUs behind.

Before, SIGTERM to ``pomsrl train`` ended it with status 143 and nothing on stderr, and the
FMU copies fmpy had extracted stayed in the temporary folder; ``kill -9`` of the supervised
training process ended the supervisor with 137, silently, although the docs promise a "process
died from SIG..." report. Each test trains the quickstart config with a private ``TMPDIR`` and
signals it once its FMUs are extracted there and a first episode is over, i.e. while it trains.
(Not while the FMUs load: fmpy's model-description check has a bare ``except: pass``, which
swallows a SIGTERM, or a Ctrl-C, that arrives in it.)
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from process_waits import wait_while_running

START_TIMEOUT_S = 180.0
STOP_TIMEOUT_S = 60.0


def start_training(tmp_path: Path, *options: str) -> tuple[subprocess.Popen[str], Path, Path]:
    """Start ``pomsrl train --config quickstart`` with its own TMPDIR; returns it once an FMU is extracted."""
    scratch, run = tmp_path / "tmpdir", tmp_path / "run"
    scratch.mkdir()
    command = [sys.executable, "-m", "pomsrl", "train", "--config", "quickstart", "--out", str(run), "--no-progress"]
    process = subprocess.Popen(
        [*command, *options],
        env={**os.environ, "TMPDIR": str(scratch)},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # a process group of its own, as a job in a shell
    )

    def under_way() -> bool:
        return any(scratch.rglob("pomsrl-fmus-*")) and episodes_done(run) > 0

    def stderr() -> str:  # read once the process is gone (kill_on_failure)
        return f" (status {process.returncode}): {process.communicate()[1]}"

    wait_while_running(
        under_way, "the training to get under way", process, START_TIMEOUT_S, stderr, poll_s=0.05, kill_on_failure=True
    )
    return process, scratch, run


def episodes_done(run: Path) -> int:
    """Training episodes the run has logged so far (rows of train.csv below its header)."""
    log = run / "train.csv"
    return max(len(log.read_text().splitlines()) - 1, 0) if log.exists() else 0


def finish(process: subprocess.Popen[str]) -> tuple[int, list[str]]:
    """Its exit status and the lines it wrote to stderr."""
    try:
        _, stderr = process.communicate(timeout=STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        process.kill()
        pytest.fail(f"pomsrl train did not stop within {STOP_TIMEOUT_S:g} s: {process.communicate()[1]}")
    return process.returncode, stderr.strip().splitlines()


def children(pid: int) -> list[int]:
    """The process ids of ``pid``'s children (Linux /proc)."""
    return [int(child) for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


@pytest.mark.parametrize(
    ("options", "to_group"),
    [((), False), ((), True), (("--step-timeout", "0"), False)],
    ids=["supervised", "supervised-process-group", "unsupervised"],
)
def test_sigterm_to_pomsrl_train_says_how_to_resume_and_removes_the_extracted_fmus(tmp_path, options, to_group) -> None:
    """To the group (``kill -TERM -PGID``, a service manager) the child gets SIGTERM twice: its own
    and the one its supervisor passes on."""
    process, scratch, run = start_training(tmp_path, *options)
    if to_group:
        os.killpg(process.pid, signal.SIGTERM)
    else:
        process.send_signal(signal.SIGTERM)
    status, lines = finish(process)
    assert lines == [f"pomsrl train: stopped by SIGTERM; resume with pomsrl train --resume {run}"]
    assert status == 128 + signal.SIGTERM
    assert list(scratch.iterdir()) == []


def test_a_killed_training_process_is_reported_by_its_supervisor_which_removes_its_fmus(tmp_path) -> None:
    process, scratch, run = start_training(tmp_path)
    (child,) = children(process.pid)
    os.kill(child, signal.SIGKILL)
    status, lines = finish(process)
    assert len(lines) == 1, lines
    assert lines[0].startswith("pomsrl train: error: the train process died from SIGKILL (")
    assert lines[0].endswith(f"; resume with pomsrl train --resume {run}")
    assert status == 128 + signal.SIGKILL
    assert list(scratch.iterdir()) == []
