"""The benchmark runner's contract, checked in seconds (CI runs the quick suite itself: make bench-quick).

A benchmark module without a quick mode, or that writes no report, would only show up minutes
into ``make bench-quick`` (a missing report: never); these tests name it at once, and check the
runner's own logic with stand-ins for the benchmark processes. Nothing here times anything.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import json
import subprocess
import sys
import threading
from pathlib import Path
from types import SimpleNamespace

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # benchmarks/ is a folder of the checkout, not an installed package
    sys.path.insert(0, str(ROOT))

from benchmarks import __main__ as runner  # noqa: E402
from benchmarks import report  # noqa: E402

BENCHMARKS = runner.benchmark_names()


def test_every_module_of_the_folder_is_a_benchmark_or_shared():
    on_disk = {path.stem for path in (ROOT / "benchmarks").glob("*.py")} - {"__init__"}
    assert set(BENCHMARKS) == on_disk - runner.SHARED
    assert runner.SHARED.issubset(on_disk)  # a renamed shared module would otherwise run as a benchmark
    assert BENCHMARKS


@pytest.mark.parametrize("name", BENCHMARKS)
def test_benchmark_takes_quick_and_writes_a_report(name):
    """The runner starts ``python -m benchmarks.<name> [--quick]``, which calls ``main(quick=...)``."""
    module = importlib.import_module(f"benchmarks.{name}")
    parameters = inspect.signature(module.main).parameters
    assert "quick" in parameters, f"benchmarks.{name}.main has no quick parameter"
    assert parameters["quick"].default is False, "main() alone must be the full run"
    others = [p for p in parameters.values() if p.name != "quick" and p.default is inspect.Parameter.empty]
    assert not others, f"the runner calls main(quick=...) only; {name} also needs {[p.name for p in others]}"
    tree = ast.parse(Path(module.__file__).read_text())
    calls = [node for node in ast.walk(tree) if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)]
    assert any(call.func.id == "argument_parser" for call in calls), f"{name}: its command line lacks --quick"
    reports = [call for call in calls if call.func.id == "write_report"]
    assert reports, f"benchmarks.{name} writes no report (write_report: a table and results/*.json)"
    for call in reports:
        assert any(keyword.arg == "quick" for keyword in call.keywords), f"{name}: write_report without quick="


def test_quick_report_goes_beside_the_full_one(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(report, "RESULTS_DIR", tmp_path)
    full = report.write_report("demo", [{"case": "a", "us": 1.0}], quick=False)
    quick = report.write_report("demo", [{"case": "a", "us": 2.0}], quick=True)
    assert (full.name, quick.name) == ("demo.json", "demo-quick.json")
    assert json.loads(full.read_text())["quick"] is False
    assert json.loads(quick.read_text())["quick"] is True
    assert json.loads(full.read_text())["rows"] == [{"case": "a", "us": 1.0}]  # not overwritten by the quick run
    assert "demo (quick)" in capsys.readouterr().out


def test_size_picks_by_the_flag():
    steps = report.Size(full=20_000, quick=1_000)
    assert (steps(False), steps(True)) == (20_000, 1_000)


def _processes(run: object) -> SimpleNamespace:
    """The runner's view of ``subprocess`` with ``run`` replaced (patching the module itself would
    also hand ``run`` to every other caller, e.g. ``platform`` asking ``uname``)."""
    return SimpleNamespace(run=run, PIPE=subprocess.PIPE, STDOUT=subprocess.STDOUT)


def test_runner_passes_quick_runs_the_rest_after_a_failure_and_fails(monkeypatch, tmp_path):
    commands: list[list[str]] = []

    def run(command: list[str], **kwargs: object) -> subprocess.CompletedProcess:
        commands.append(command)
        return subprocess.CompletedProcess(command, 3 if command[2] == "benchmarks.a_broken" else 0)

    monkeypatch.setattr(report, "RESULTS_DIR", tmp_path)
    monkeypatch.setattr(runner, "benchmark_names", lambda: ["a_broken", "b_fine"])
    monkeypatch.setattr(runner, "subprocess", _processes(run))
    assert runner.main(["--quick"]) == 1
    assert [command[1:] for command in commands] == [
        ["-m", "benchmarks.a_broken", "--quick"],
        ["-m", "benchmarks.b_fine", "--quick"],
    ]
    rows = json.loads((tmp_path / "benchmarks-quick.json").read_text())["rows"]
    assert [(row["benchmark"], row["status"]) for row in rows] == [
        ("a_broken", "FAILED (exit 3)"),
        ("b_fine", "ok"),
        ("total", ""),
    ]
    assert runner.main(["b_fine"]) == 0
    assert commands[-1][1:] == ["-m", "benchmarks.b_fine"]


def test_runner_with_jobs_runs_benchmarks_at_once_and_prints_each_output_whole(monkeypatch, tmp_path, capsys):
    both_running = threading.Barrier(2, timeout=10)  # broken (and the test failed) unless the two overlap

    def run(command: list[str], **kwargs: object) -> subprocess.CompletedProcess:
        assert kwargs["stdout"] is subprocess.PIPE
        both_running.wait()
        return subprocess.CompletedProcess(command, 0, stdout=f"{command[2]} table\n{command[2]} wrote\n")

    monkeypatch.setattr(report, "RESULTS_DIR", tmp_path)
    monkeypatch.setattr(runner, "benchmark_names", lambda: ["a_first", "b_second"])
    monkeypatch.setattr(runner, "subprocess", _processes(run))
    assert runner.main(["--quick", "--jobs", "2"]) == 0
    out = capsys.readouterr().out
    first, second = (
        "benchmarks.a_first table\nbenchmarks.a_first wrote\n",
        "benchmarks.b_second table\nbenchmarks.b_second wrote\n",
    )
    assert first in out and second in out and out.index(first) < out.index(second)
    with pytest.raises(SystemExit) as exit_info:
        runner.main(["--jobs", "0"])
    assert exit_info.value.code == 2 and "--jobs takes a count of 1 or more, got 0" in capsys.readouterr().err


def test_runner_refuses_an_unknown_name(capsys):
    with pytest.raises(SystemExit) as exit_info:
        runner.main(["no_such_benchmark", "--quick"])
    assert exit_info.value.code == 2
    assert "no benchmark no_such_benchmark" in capsys.readouterr().err
