"""``pomsrl simulate | head``: a reader that leaves early ends the command quietly.

Before, the supervisor's relay thread died with ``Exception in thread pomsrl-relay ...
BrokenPipeError`` and, with ``--step-timeout 0``, the command itself with a traceback and exit
status 1. Now both exit like any Unix tool whose reader is gone: nothing on stderr, status 141
(128 + SIGPIPE) when output was lost. ``head -n 0`` exits before reading anything, so the first
line written finds the pipe closed every time; ``head -n 1`` is the pipeline users write.
``pomsrl evaluate``, ``derive`` and ``spec eval``, whose files are what they are for, finish them.
"""

from __future__ import annotations

import shlex
import signal
import subprocess
import sys
from pathlib import Path

import pytest

BROKEN_PIPE_STATUS = 128 + signal.SIGPIPE


def pipeline(
    tmp_path: Path, reader: str, *options: str, command: tuple[str, ...] = ("simulate",)
) -> tuple[int, str, str]:
    """Run ``pomsrl COMMAND --out RUN ... | READER`` in a shell; (its status, its stderr, what the reader printed)."""
    writer = [sys.executable, "-m", "pomsrl", *command, "--out", str(tmp_path / "run"), *options]
    script = f"{shlex.join(writer)} 2> {shlex.quote(str(tmp_path / 'stderr'))} | {reader}; exit ${{PIPESTATUS[0]}}"
    result = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=300)
    return result.returncode, (tmp_path / "stderr").read_text(), result.stdout


@pytest.mark.parametrize("options", [(), ("--step-timeout", "0")], ids=["supervised", "unsupervised"])
def test_simulate_into_a_reader_that_reads_nothing_exits_quietly(tmp_path, options) -> None:
    status, stderr, _ = pipeline(tmp_path, "head -n 0", *options)
    assert "Traceback" not in stderr and "Exception" not in stderr and "Error" not in stderr, stderr
    assert stderr == ""
    assert status == BROKEN_PIPE_STATUS


@pytest.mark.parametrize("options", [(), ("--step-timeout", "0")], ids=["supervised", "unsupervised"])
def test_simulate_into_head_prints_the_first_line_and_exits_quietly(tmp_path, options) -> None:
    status, stderr, shown = pipeline(tmp_path, "head -n 1", *options)
    assert shown.startswith("car_following: 300 steps") and shown.count("\n") == 1
    assert stderr == ""
    # whether output was still unread when head left depends on timing: all read (0) or cut off (141)
    assert status in (0, BROKEN_PIPE_STATUS)


def written_trace(tmp_path: Path) -> str:
    """A trace for ``spec eval``: x over ten samples, 0.1 s apart."""
    trace = tmp_path / "trace.csv"
    trace.write_text("time,x\n" + "".join(f"{0.1 * k:.1f},{k - 4}\n" for k in range(10)))
    return str(trace)


@pytest.mark.parametrize(
    ("command", "written"),
    [
        (("evaluate", "--baseline", "idm", "--episodes", "1"), "run/evaluation.json"),
        (("derive",), "run/derivation.json"),
        (("spec", "eval", "x > 0", "TRACE"), "run"),
    ],
    ids=["evaluate", "derive", "spec-eval"],
)
def test_a_command_into_a_reader_that_reads_nothing_still_writes_its_files(tmp_path, command, written) -> None:
    """Commands whose files are their result finish them; only the summary lines are lost."""
    command = tuple(written_trace(tmp_path) if part == "TRACE" else part for part in command)
    status, stderr, _ = pipeline(tmp_path, "head -n 0", command=command)
    assert stderr == ""
    assert status == BROKEN_PIPE_STATUS  # it could not show its summary ...
    assert (tmp_path / written).is_file() and (tmp_path / written).stat().st_size > 0  # ... but kept its result
