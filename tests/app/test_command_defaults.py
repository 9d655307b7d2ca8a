"""Every ``pomsrl`` subcommand, started with only its required arguments, does its job.

The defaults are what a new user meets first, and what rotted: ``pomsrl monitor serve`` with
its default spec failed at its first line while every test passed, because each test named
its spec. Here each leaf of the command tree runs as a user would type it, in a fresh folder:
services with ``--lifetime``, the long jobs (a 300k-step training, the full comparison)
interrupted with Ctrl-C once they are under way. Each must end as expected (exit 0, or the
one-line message of an interrupt) and never print a traceback. A subcommand added without an
entry in :data:`CASES` fails :func:`test_every_subcommand_has_a_case`.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from process_waits import wait_while_running

from pomsrl.app.cli import build_parser

TRACEBACK = "Traceback (most recent call last)"
TIMEOUT_S = 300.0


@dataclass(frozen=True)
class Case:
    """How a subcommand is started with its defaults and what shows that it did its job.

    :param arguments: the required arguments only (``{trace}`` is a recorded trajectory).
    :param interrupt_after: for a job of minutes or hours: this text in its output shows it is
        under way, then it gets SIGINT and must stop with exit 130 and one line saying so.
    :param creates: files (glob patterns in the working folder) a finished run must have written.
    :param prints: text its output must hold.
    :param fails_with: it cannot do its job here (nothing to work on): the start of the one-line
        error it must print instead, with exit 1.
    """

    arguments: tuple[str, ...] = ()
    interrupt_after: str | None = None
    creates: tuple[str, ...] = field(default=())
    prints: str = ""
    fails_with: str | None = None


LIFETIME = ("--lifetime", "2")
CASES: dict[str, Case] = {
    "fmus build": Case(prints="up-to-date"),
    "simulate": Case(creates=("runs/simulate-car_following-*/trajectory.csv",), prints="reached the stop time"),
    "scenario export-ssp": Case(("car_following", "--out", "car_following.ssp"), creates=("car_following.ssp",)),
    "train": Case(interrupt_after="step/s"),
    "evaluate": Case(("pom-sddpg",), creates=("runs/evaluate-pom-sddpg/evaluation.json",), prints="pom-sddpg"),
    "spec check": Case(("default",), prints="horizon"),
    "spec eval": Case(("default", "{trace}"), prints="satisf"),
    "spec export-fmu": Case(("default", "--dt", "0.1", "--out", "Monitor.fmu"), creates=("Monitor.fmu",)),
    "derive": Case(prints="d_f_safe"),
    "experiment disturbance": Case(creates=("runs/disturbance/summary.json",), prints="violating"),
    "experiment compare": Case(interrupt_after="to train in"),
    "experiment report": Case(fails_with="pomsrl experiment: error: nothing to report: "),
    "cosim serve": Case(LIFETIME, prints="ready"),
    "monitor serve": Case(LIFETIME, prints="ready"),
    "router": Case(LIFETIME, prints="ready"),
    "demo": Case(creates=("runs/demo/summary.json",)),
}
"""Each subcommand of ``pomsrl`` by its words, with the case that runs it."""


def leaves(parser: argparse.ArgumentParser, words: tuple[str, ...] = ()) -> list[str]:
    """The subcommands that take no further subcommand, as ``"spec eval"``."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return [leaf for name, child in action.choices.items() for leaf in leaves(child, (*words, name))]
    return [" ".join(words)]


def test_every_subcommand_has_a_case() -> None:
    assert sorted(leaves(build_parser())) == sorted(CASES)


@pytest.fixture(scope="module")
def trace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A trajectory recorded by ``pomsrl simulate`` with its defaults."""
    folder = tmp_path_factory.mktemp("trace")
    result = subprocess.run(
        [sys.executable, "-m", "pomsrl", "simulate", "--out", str(folder)], capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stderr
    return folder / "trajectory.csv"


def _terminal_sigint() -> None:
    """Give the job the default SIGINT a terminal gives it. A CI runner that starts the tests in
    the background of a non-interactive shell hands them SIGINT ignored, which every child would
    inherit, and then no Ctrl-C could be tested."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _interrupt_when_under_way(process: subprocess.Popen[str], marker: str, log: Path) -> None:
    """Wait for ``marker`` in the output (the job is under way), then press Ctrl-C."""
    wait_while_running(
        lambda: marker in log.read_text(),
        repr(marker),
        process,
        TIMEOUT_S,
        output=lambda: f":\n{log.read_text()[-3000:]}",
        poll_s=0.2,
        kill_on_failure=True,
    )
    assert process.poll() is None, f"ended before it was interrupted:\n{log.read_text()[-3000:]}"
    os.killpg(process.pid, signal.SIGINT)


@pytest.mark.parametrize("command", sorted(CASES))
def test_subcommand_with_its_defaults(command: str, tmp_path: Path, trace: Path) -> None:
    case = CASES[command]
    arguments = [argument.replace("{trace}", str(trace)) for argument in case.arguments]
    log = tmp_path / "output.log"
    with log.open("w") as output:
        process = subprocess.Popen(
            [sys.executable, "-m", "pomsrl", *command.split(), *arguments],
            cwd=tmp_path,
            stdout=output,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,  # Ctrl-C reaches the whole job, as in a terminal
            preexec_fn=_terminal_sigint,
        )
        if case.interrupt_after is not None:
            _interrupt_when_under_way(process, case.interrupt_after, log)
        try:
            code = process.wait(TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            pytest.fail(f"`pomsrl {command}` did not end within {TIMEOUT_S:g} s:\n{log.read_text()[-3000:]}")
    text = log.read_text()
    assert TRACEBACK not in text, text[-5000:]
    if case.interrupt_after is not None:
        assert code == 130, text[-3000:]
        assert f"pomsrl {command.split()[0]}: interrupted" in text.splitlines()[-1], text[-3000:]
        return
    if case.fails_with is not None:
        assert code == 1, text[-3000:]
        assert text.startswith(case.fails_with) and text.count("\n") == 1, text[-3000:]
        return
    assert code == 0, text[-3000:]
    assert case.prints in text, text[-3000:]
    for pattern in case.creates:
        assert list(tmp_path.glob(pattern)), f"no {pattern} after `pomsrl {command}`:\n{text[-3000:]}"
    if command == "evaluate":
        assert json.loads((tmp_path / case.creates[0]).read_text())["policy"]
