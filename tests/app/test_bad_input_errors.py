"""Bad input gets a clear error naming what is wrong and where, never a
traceback or a silent wrong answer (each case failed on main before the issue)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pomsrl.app.cli import main
from pomsrl.monitor import BatchMonitor, OnlineMonitor, parse
from pomsrl.monitor.errors import SignalError

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "cosim"))
from faulty_fmu import faulty_fmu


def _eval(capsys, trace: Path, *extra: str) -> tuple[int, str]:
    code = main(["spec", "eval", "x > 0", str(trace), *extra])
    return code, capsys.readouterr().err


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"time,x,x\n0,1,2\n0.1,1,2\n", "trace.csv:1: column(s) 'x' appear more than once"),
        (b"time,x\n0,1\n0.1,1e400\n", "trace.csv:3: column 'x': 1e400 is beyond the range of doubles"),
        (b"time,x\n0.2,1\n0.1,1\n0,1\n", "time column is not increasing: line 3 has t = 0.1 s after 0.2 s"),
        (b"time,x\n0,1\n0,1\n", "time column is not increasing: line 3 has t = 0 s after 0 s"),
        (b"time,x\n0,1\n0.1,1\n0.3,1\n", "time column is not sampled every dt = 0.1 s: line 4 is 0.2 s"),
        ("time,x\n0,1\n0.1,2\n".encode("utf-16"), "trace.csv is not UTF-8 text"),
        (b"\x00\x01\xff\xfe binary", "trace.csv is not UTF-8 text"),
    ],
)
def test_spec_eval_refuses_bad_traces(tmp_path, capsys, content, message):
    trace = tmp_path / "trace.csv"
    trace.write_bytes(content)
    code, err = _eval(capsys, trace)
    assert code == 1 and message in err, err
    assert "Traceback" not in err


def test_spec_eval_reads_a_utf8_bom_and_checks_the_time_column_against_dt(tmp_path, capsys):
    trace = tmp_path / "trace.csv"
    trace.write_bytes(b"\xef\xbb\xbftime,x\n0,1\n0.1,2\n")
    assert main(["spec", "eval", "x > 0", str(trace)]) == 0
    assert "samples:    2 (dt = 0.1 s)" in capsys.readouterr().out
    code, err = _eval(capsys, trace, "--dt", "0.05")
    assert code == 1 and "time column is not sampled every dt = 0.05 s" in err


SCENARIO = """
[simulation]
{simulation}

[instances.bad]
fmu = "{fmu}"

[actions.push]
to = "bad.u"
range = [-1.0, 1.0]

[signals]
y = "bad.y"
{signals}
"""


@pytest.mark.parametrize(
    ("simulation", "message"),
    [
        ("dt = inf\nstop_time = 1.0", "dt must be a positive, finite number of seconds, got inf"),
        ("dt = 0.1\nstop_time = 0.05", "stop_time 0.05 s is shorter than one step dt = 0.1 s"),
        ("dt = 0.1\nstop_time = 1.05", "stop_time 1.05 s is not a multiple of dt = 0.1 s"),
        ("dt = 1e-300\nstop_time = 1.0", "= 1e+300 steps, more than 1e+08"),
        ("dt = 0.1\nstop_time = 1e308", "= inf steps, more than 1e+08"),
    ],
)
def test_simulate_refuses_scenarios_that_would_run_no_or_cut_steps(tmp_path, capsys, simulation, message):
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO.format(simulation=simulation, fmu=faulty_fmu(tmp_path), signals=""))
    assert main(["simulate", str(path), "--out", str(tmp_path / "run"), "--step-timeout", "0"]) == 1
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err


def test_a_signal_dividing_by_zero_names_the_expression_and_keeps_the_run(tmp_path, capsys):
    path = tmp_path / "s.toml"
    signals = 'r = "1.0 / (bad.y - 2.0)"'
    path.write_text(SCENARIO.format(simulation="dt = 0.1\nstop_time = 1.0", fmu=faulty_fmu(tmp_path), signals=signals))
    assert main(["simulate", str(path), "--out", str(tmp_path / "run"), "--step-timeout", "0"]) == 1
    out = capsys.readouterr().out
    assert "signal 'r' = 1.0 / (bad.y - 2.0) cannot be evaluated at t=0.2 s: ZeroDivisionError" in out
    assert "(with bad.y=2.0)" in out
    assert (tmp_path / "run" / "trajectory.csv").read_text().count("\n") == 3  # t = 0, 0.1 kept


@pytest.mark.skipif(shutil.which("unshare") is None, reason="needs unshare(1) for a read-only bind mount")
@pytest.mark.parametrize("command", ["simulate", "train"])
def test_a_read_only_output_folder_is_refused_clearly(tmp_path, command):
    folder = tmp_path / "ro"
    folder.mkdir()
    extra = ["--config", "quickstart"] if command == "train" else []
    pomsrl = f"{sys.executable} -m pomsrl {command} {' '.join(extra)} --out {folder}/run --step-timeout 0"
    script = f"mount --bind {folder} {folder} && mount -o remount,ro,bind {folder} && {pomsrl}"
    result = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=120)
    if "mount:" in result.stderr:
        pytest.skip(f"no mount namespace here: {result.stderr.strip()}")
    assert result.returncode == 1
    assert f"pomsrl {command}: error: cannot use {folder}/run: Read-only file system" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize(
    ("sample", "message"),
    [
        ({"x": 10**400}, "signal 'x' is beyond the range of doubles"),
        (None, "a sample is a mapping of signal name to value (e.g. a dict), got NoneType"),
        ([1.0], "a sample is a mapping of signal name to value (e.g. a dict), got list"),
    ],
)
def test_the_monitor_api_raises_its_documented_error(sample, message):
    monitor = OnlineMonitor("x > 0", 0.1)
    with pytest.raises(SignalError, match=message.replace("(", r"\(").replace(")", r"\)")):
        monitor.update(sample)
    assert monitor.step == 0 and monitor.update({"x": 1.0}) == 1.0


@pytest.mark.parametrize(
    ("indices", "message"),
    [([5], "monitor index 5 does not exist; this batch has 2"), ([0.5], "reset takes indices of monitors")],
)
def test_batch_reset_names_the_bad_index(indices, message):
    batch = BatchMonitor("x > 0", 0.1, 2)
    with pytest.raises(SignalError, match=message):
        batch.reset(indices)
    batch.reset([1])
    assert np.isnan(batch.robustness[1])


@pytest.mark.parametrize("depth", [1, 25, 49])
def test_stacked_prefix_operators_print_to_text_that_parses_back(depth):
    formula = parse("not " * depth + "once[0, 1] x > 0")
    assert parse(str(formula)) == formula
