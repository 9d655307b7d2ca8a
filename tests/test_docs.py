"""The commands and code the README and docs/ show a user run, exactly as written.

What nothing runs rots: the layout change once broke ``make bench`` and the monitor's default
spec while every test passed, because no test ran what the pages tell a reader to type. Here
each fenced block of README.md and docs/*.md is run (``sh``, ``python``), parsed (``toml``)
or checked against the command line's parser (usage lines and inline ``pomsrl ...`` spans);
:mod:`docs_blocks` describes the markers a page uses for a block that needs a short budget,
its own shells, or cannot run here (with the reason next to it).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import pytest
from docs_blocks import LANGUAGES, PAGES, REPO, Block, all_blocks, commands, inline_commands

from pomsrl.app.cli import build_parser

BLOCKS = all_blocks()
TIMEOUT_S = 600.0
"""The most one block may take: a hung command fails its test instead of CI."""
READY_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 20.0
TRACEBACK = "Traceback (most recent call last)"


def _ids(block: Block) -> str:
    return block.name


def _of(language: str) -> list[Block]:
    return [block for block in BLOCKS if block.language == language and block.marker("skip") is None]


def _environment() -> dict[str, str]:
    """The user's shell: the project's venv first on PATH (where ``pomsrl`` and ``python`` are)."""
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.pop("PYTHONPATH", None)
    return env


def _run(command: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        command, cwd=cwd, env=_environment(), capture_output=True, text=True, timeout=TIMEOUT_S, check=False
    )


def _assert_clean(what: str, result: subprocess.CompletedProcess[str]) -> None:
    output = f"--- stdout\n{result.stdout[-4000:]}\n--- stderr\n{result.stderr[-4000:]}"
    assert result.returncode == 0, f"{what} exited {result.returncode}\n{output}"
    assert TRACEBACK not in result.stdout + result.stderr, f"{what} printed a traceback\n{output}"


def test_every_block_declares_a_known_language_and_every_skip_its_reason() -> None:
    problems = [f"{b.name}: language {b.language!r} not in {LANGUAGES}" for b in BLOCKS if b.language not in LANGUAGES]
    problems += [f"{b.name}: skip without a reason" for b in BLOCKS if b.marker("skip") == ""]
    known = {"skip", "replace", "synopsis", "shells"}
    problems += [f"{b.name}: unknown marker {kind!r}" for b in BLOCKS for kind, _ in b.markers if kind not in known]
    assert not problems, "\n".join(problems)
    assert len(BLOCKS) > 30  # the pages were read at all


@pytest.mark.parametrize("block", [b for b in _of("sh") if b.marker("synopsis") is None], ids=_ids)
def test_shell_block_runs(block: Block, tmp_path: Path) -> None:
    script = block.runnable_text(tmp_path)
    if block.marker("shells") is not None:
        _run_in_shells(block, commands(script), tmp_path)
        return
    (tmp_path / "block.sh").write_text(script)
    _assert_clean(block.name, _run(["bash", "-euo", "pipefail", "block.sh"], tmp_path))


@pytest.mark.parametrize("block", _of("python"), ids=_ids)
def test_python_block_runs(block: Block, tmp_path: Path) -> None:
    (tmp_path / "block.py").write_text(block.runnable_text(tmp_path))
    _assert_clean(block.name, _run([sys.executable, "block.py"], tmp_path))


@pytest.mark.parametrize("block", _of("toml"), ids=_ids)
def test_toml_block_parses(block: Block) -> None:
    try:
        tomllib.loads(block.text)
    except tomllib.TOMLDecodeError as error:
        pytest.fail(f"{block.name}: {error}")


def _usage_lines() -> list[tuple[str, str]]:
    lines = [
        (block.name, command)
        for block in BLOCKS
        if block.language == "sh" and block.marker("skip") is None
        for command in commands(block.text)
        if command.startswith("pomsrl ")
    ]
    lines += [(f"{page.relative_to(REPO)}:{line}", text) for page in PAGES for line, text in inline_commands(page)]
    return lines


def usage_problems(line: str, top: argparse.ArgumentParser) -> list[str]:
    """What in a usage line the parser does not know: a subcommand or an option.

    Words in capitals are placeholders (``pomsrl COMMAND --help``): the walk stops there.
    """
    words = re.sub(r"[\[\]]", " ", line.split("#", 1)[0]).split()[1:]
    parser, problems = top, []
    for word in words:
        if word.startswith("--"):
            option = word.split("=", 1)[0].rstrip(",")
            known = {o for action in [*parser._actions, *top._actions] for o in action.option_strings}
            if option not in known:
                problems.append(f"{option} is not an option of {parser.prog!r}")
            continue
        subcommands = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
        if subcommands is None or word.startswith("-"):
            continue
        if word.isupper() or not re.fullmatch(r"[a-z][a-z0-9-]*", word):
            break
        if word not in subcommands.choices:
            problems.append(f"{word!r} is not a subcommand of {parser.prog!r} ({', '.join(subcommands.choices)})")
            break
        parser = subcommands.choices[word]
    return problems


@pytest.fixture(scope="module")
def parser() -> argparse.ArgumentParser:
    return build_parser()


def test_usage_lines_name_real_subcommands_and_options(parser: argparse.ArgumentParser) -> None:
    lines = _usage_lines()
    problems = [f"{where}: `{text}`: {p}" for where, text in lines for p in usage_problems(text, parser)]
    assert not problems, "\n".join(problems)
    assert len(lines) > 30


def test_the_usage_check_finds_what_does_not_exist(parser: argparse.ArgumentParser) -> None:
    assert usage_problems("pomsrl train --algo ddpg [--seed N]", parser) == []
    assert usage_problems("pomsrl COMMAND --help", parser) == []
    assert usage_problems("pomsrl train --sed 3", parser) == ["--sed is not an option of 'pomsrl train'"]
    assert usage_problems("pomsrl monitor srve", parser)[0].startswith("'srve' is not a subcommand")


_REPO_PATH = re.compile(r"`((?:[A-Za-z0-9_.-]+/)+[A-Za-z0-9_.-]+\.(?:py|json5|c|h|toml|md|sh|yaml))`")
"""An inline code span naming a file of the checkout (absolute paths are the reader's, not ours)."""


def test_files_the_pages_name_exist() -> None:
    named = [
        (f"{page.relative_to(REPO)}:{number}", match.group(1))
        for page in PAGES
        for number, line in enumerate(page.read_text(encoding="utf-8").splitlines(), start=1)
        for match in _REPO_PATH.finditer(line)
    ]
    missing = [f"{where}: {path}" for where, path in named if not (REPO / path).exists()]
    assert not missing, "\n".join(missing)
    assert len(named) > 50


# -- a block whose commands each run in a shell of their own ----------------------------------------


def _start_service(command: str, cwd: Path, log: Path) -> subprocess.Popen[str]:
    """Start one service and wait for its ready line (stderr goes to ``log``)."""
    process = subprocess.Popen(
        ["bash", "-c", f"exec {command}"],
        cwd=cwd,
        env=_environment(),
        stdout=subprocess.PIPE,
        stderr=log.open("w"),
        text=True,
        start_new_session=True,
    )
    lines: list[str] = []

    def read() -> None:
        assert process.stdout is not None
        for line in process.stdout:
            lines.append(line)
            if "ready" in line:
                return

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(READY_TIMEOUT_S)
    if not any("ready" in line for line in lines):
        process.kill()
        pytest.fail(f"`{command}` printed no ready line within {READY_TIMEOUT_S:g} s: {lines}\n{log.read_text()}")
    return process


def _run_in_shells(block: Block, steps: list[str], tmp: Path) -> None:
    *services, foreground = steps
    started: list[tuple[str, subprocess.Popen[str], Path]] = []
    try:
        for number, command in enumerate(services):
            log = tmp / f"service{number}.log"
            started.append((command, _start_service(command, tmp, log), log))
        _assert_clean(f"{block.name}: `{foreground}`", _run(["bash", "-c", foreground], tmp))
    finally:
        for _, process, _ in started:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGTERM)
        deadline = time.monotonic() + STOP_TIMEOUT_S
        for command, process, log in started:
            try:
                process.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
                pytest.fail(f"`{command}` did not stop within {STOP_TIMEOUT_S:g} s of SIGTERM")
            if process.stdout is not None:
                process.stdout.close()
            errors = log.read_text()
            assert process.returncode == 0, f"`{command}` exited {process.returncode} on SIGTERM:\n{errors}"
            assert TRACEBACK not in errors, f"`{command}` printed a traceback:\n{errors}"
