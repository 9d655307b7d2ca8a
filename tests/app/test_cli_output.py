"""What the command line prints besides results: log levels per ``-v``, and usage errors.

``-v`` is for what pomsrl does (FMUs loaded, scenario, seed, output folder); the libraries'
own chatter (matplotlib's font manager wrote 226 of 243 lines of ``-vv simulate``) appears
only with ``-vvv``. A mistyped option shows the usage of the subcommand it was given to.
"""

from __future__ import annotations

import logging
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pomsrl import logsetup


def _pomsrl(arguments: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    # a fresh matplotlib cache makes matplotlib log (its font manager regenerates the cache)
    env = {**os.environ, "MPLCONFIGDIR": str(cwd / "mpl")}
    return subprocess.run(
        [sys.executable, "-m", "pomsrl", *arguments], cwd=cwd, env=env, capture_output=True, text=True, check=False
    )


def _loggers(stderr: str) -> set[str]:
    """The names of the loggers whose records ``stderr`` holds (``LEVEL name: message``)."""
    return {m.group(2) for m in re.finditer(r"^(DEBUG|INFO|WARNING|ERROR) (\S+):", stderr, re.M)}


@pytest.mark.parametrize("verbosity", [1, 2, 3])
def test_each_v_adds_pomsrl_detail_and_only_vvv_adds_the_libraries(verbosity: int, tmp_path: Path) -> None:
    result = _pomsrl([f"-{'v' * verbosity}", "simulate", "--out", "run"], tmp_path)
    assert result.returncode == 0, result.stderr
    loggers = _loggers(result.stderr)
    foreign = {name for name in loggers if not name.startswith("pomsrl")}
    assert bool(foreign) == (verbosity == 3), result.stderr[-3000:]
    assert "pomsrl.cosim.fmu" in loggers  # which FMU files were loaded, from where
    assert re.search(r"instance ego: loaded \S+Vehicle\.fmu \(FMI 2\.0 Co-Simulation", result.stderr)
    assert re.search(r"simulating car_following under the idm controller, seed 0, into run", result.stderr)
    assert "scenario car_following (" in result.stderr
    assert ("DEBUG pomsrl." in result.stderr) == (verbosity >= 2)


def test_without_v_only_warnings_and_results_are_printed(tmp_path: Path) -> None:
    result = _pomsrl(["simulate", "--out", "run"], tmp_path)
    assert result.returncode == 0 and _loggers(result.stderr) == set(), result.stderr


def test_levels_per_verbosity() -> None:
    assert logsetup.levels(0) == (logging.WARNING, logging.WARNING)
    assert logsetup.levels(1) == (logging.INFO, logging.WARNING)
    assert logsetup.levels(2) == (logging.DEBUG, logging.WARNING)
    assert logsetup.levels(5) == (logging.DEBUG, logging.DEBUG)


@pytest.mark.parametrize(
    ("arguments", "usage"),
    [
        (["simulate", "--bogus"], "usage: pomsrl simulate "),
        (["cosim", "serve", "--bogus", "1"], "usage: pomsrl cosim serve "),
        (["spec", "check", "x > 0", "--bogus"], "usage: pomsrl spec check "),
    ],
)
def test_an_unknown_option_shows_the_usage_of_its_subcommand(arguments: list[str], usage: str, tmp_path: Path) -> None:
    result = _pomsrl(arguments, tmp_path)
    assert result.returncode == 2
    assert result.stderr.startswith(usage), result.stderr
    assert "unrecognized arguments: --bogus" in result.stderr.splitlines()[-1]
