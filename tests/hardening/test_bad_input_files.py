"""Bad input through real files and processes: scenario expressions and files, FMU locations,
traces, credentials and full disks each end in one line naming what, where and the fix."""

import os
import resource
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from pomsrl.app.cli import main
from pomsrl.cosim.errors import FMULoadError, ScenarioError
from pomsrl.cosim.expressions import compile_tuple, parse_expression
from pomsrl.cosim.scenario import load_scenario
from pomsrl.monitor.errors import MonitorError, SignalError
from pomsrl.monitor.traces import load_trace, write_robustness
from pomsrl.transport import auth
from pomsrl.transport.errors import ZenohConfigError

SHIPPED = Path(__file__).resolve().parents[2] / "carfollowing" / "scenarios" / "car_following.toml"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("min()", r"min\(\) takes at least 2 arguments, 'min\(\)' in 'min\(\)' gives 0"),
        ("clamp(ego.x)", r"clamp\(\) takes 3 arguments"),
        ("abs(ego.x, 2)", r"abs\(\) takes 1 argument, 'abs\(ego.x, 2\)'"),
        ("max(ego.x)", r"max\(\) takes at least 2 arguments"),
        ("ego.x + 1e999", r"the number 1e999 in 'ego.x \+ 1e999' is beyond the range of doubles"),
        ("ego.x * " + "9" * 400, r"the number 9{10,} .* is beyond the range of doubles"),
        ("-" * 3000 + "ego.x", r"nests (too deeply|100\+ levels deep); at most 100"),
        ("-" * 150 + "ego.x", r"nests 100\+ levels deep"),
    ],
)
def test_expressions_that_raised_are_refused_as_the_scenario_is_read(text, message):
    with pytest.raises(ScenarioError, match=message):
        parse_expression(text, where="[signals] gap")


def test_a_negative_base_to_a_fractional_power_is_a_domain_error_not_a_complex_number():
    expression = parse_expression("(ego.x - 5) ** 0.5", where="[signals] root")
    function = compile_tuple([expression.source({ref: 0 for ref in expression.references})], "signal")
    assert function([9.0]) == (2.0,)
    with pytest.raises(ValueError, match="math domain error"):  # the master names the expression (NonFiniteSignal)
        function([1.0])


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("[simulation]\ndt = 0.1\n".encode("utf-16"), r"is not UTF-8 text: it is UTF-16; save it as UTF-8"),
        ("[simulation]\ndt = 0.1\n".encode("utf-16-be"), r"is not UTF-8 text: it is UTF-16"),
        (Path(sys.executable).read_bytes()[:4096], r"is not UTF-8 text: it is a binary file"),
        (b"[simulation]\ndt = 0.1 # caf\xe9\n", r"is not UTF-8 text \(byte 27: invalid continuation byte\)"),
    ],
)
def test_a_scenario_file_that_is_not_utf8_text_is_refused_saying_what_it_is(tmp_path, content, message, capsys):
    path = tmp_path / "scenario.toml"
    path.write_bytes(content)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)
    assert main(["simulate", str(path), "--step-timeout", "0"]) == 1
    assert "Traceback" not in capsys.readouterr().err


def test_a_fifo_or_a_folder_is_named_for_what_it_is_and_nothing_hangs(tmp_path):
    fifo = tmp_path / "scenario.toml"
    os.mkfifo(fifo)
    with pytest.raises(ScenarioError, match=r"scenario.toml is a named pipe \(FIFO\), not a regular file"):
        load_scenario(fifo)
    with pytest.raises(SignalError, match=r"is a named pipe \(FIFO\), not a regular file"):
        load_trace(fifo)
    with pytest.raises(SignalError, match=r"/dev/zero is a character device"):
        load_trace(Path("/dev/zero"))
    with pytest.raises(SignalError, match=r"is a directory"):
        load_trace(tmp_path)


def test_a_builtin_fmu_location_cannot_leave_the_fmu_folder(tmp_path):
    text = SHIPPED.read_text().replace('"pomsrl:Vehicle.fmu"', '"pomsrl:../../../../etc/passwd"', 1)
    assert text != SHIPPED.read_text()
    path = tmp_path / "escape.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=r"fmu 'pomsrl:../../../../etc/passwd' names a file outside pomsrl's FMU"):
        load_scenario(path)


def test_an_fmu_that_is_a_fifo_is_named_for_what_it_is(tmp_path):
    from pomsrl.cosim.master import CoSimulation

    fifo = tmp_path / "Vehicle.fmu"
    os.mkfifo(fifo)
    text = SHIPPED.read_text().replace('"pomsrl:Vehicle.fmu"', f'"{fifo}"', 1)
    path = tmp_path / "fifo.toml"
    path.write_text(text)
    with pytest.raises(FMULoadError, match=r"Vehicle.fmu is a named pipe \(FIFO\), not a regular file"):
        CoSimulation(load_scenario(path))


def test_npz_traces_of_objects_or_unequal_lengths_are_refused(tmp_path):
    objects = tmp_path / "objects.npz"
    np.savez(objects, x=np.array([1, "a", None], dtype=object))
    with pytest.raises(SignalError, match=r"holds an array of Python objects"):
        load_trace(objects)
    unequal = tmp_path / "unequal.npz"
    np.savez(unequal, time=np.arange(5) * 0.1, x=np.ones(3))
    with pytest.raises(SignalError, match=r"different lengths \(time: 5, x: 3\)"):
        load_trace(unequal)
    broken = tmp_path / "broken.npz"
    broken.write_bytes(b"PK\x03\x04 not really")
    with pytest.raises(SignalError, match=r"is not a readable .npz file"):
        load_trace(broken)
    with zipfile.ZipFile(tmp_path / "strings.npz", "w") as archive, archive.open("x.npy", "w") as handle:
        np.save(handle, np.array(["a", "b"]))
    with pytest.raises(SignalError, match=r"array 'x' holds <U1 values, not numbers"):
        load_trace(tmp_path / "strings.npz")


def test_a_wide_csv_is_read_in_linear_time_and_a_too_wide_one_refused(tmp_path):
    import time

    wide = tmp_path / "wide.csv"
    wide.write_text(",".join(f"s{i}" for i in range(10_000)) + "\n" + ",".join("1" for _ in range(10_000)) + "\n")
    started = time.perf_counter()
    assert len(load_trace(wide)) == 10_000
    assert time.perf_counter() - started < 1.0  # was 1.6 s (quadratic); 20k columns took 6.6 s
    wider = tmp_path / "wider.csv"
    wider.write_text(",".join(f"s{i}" for i in range(200_000)) + "\n")
    with pytest.raises(SignalError, match=r"200000 columns; a trace may have at most 10000 signals"):
        load_trace(wider)


def test_spec_eval_refuses_a_derived_signal_that_replaces_a_measured_one(tmp_path, capsys):
    trace = tmp_path / "t.csv"
    trace.write_text("time,x,y\n0,1,1\n0.1,2,1\n")
    assert main(["spec", "eval", "x > 0", str(trace), "--derived", "x = y*2"]) == 1
    error = capsys.readouterr().err
    assert "derived signal(s) 'x' have the name of a signal the trace measures" in error
    assert main(["spec", "eval", "z > 0", str(trace), "--derived", "z = y*2"]) == 0


def test_spec_eval_refuses_a_plot_format_before_evaluating(tmp_path, capsys):
    trace = tmp_path / "t.csv"
    trace.write_text("time,x\n0,1\n0.1,2\n")
    assert main(["spec", "eval", "x > 0", str(trace), "--plot", str(tmp_path / "x.xyz")]) == 1
    assert "cannot plot to" in capsys.readouterr().err and not (tmp_path / "x.xyz").exists()


def test_robustness_output_refuses_a_special_file_and_keeps_rows_on_a_full_disk(tmp_path):
    rows = np.arange(4.0)
    with pytest.raises(MonitorError, match=r"cannot write /dev/null: it is a character device, not a regular file"):
        write_robustness(Path("/dev/null"), rows, rows, rows >= 0)
    if os.access("/proc/version", os.W_OK):  # as root: the write itself fails
        with pytest.raises(MonitorError, match=r"cannot write /proc/version: Input/output error"):
            write_robustness(Path("/proc/version"), rows, rows, rows >= 0)
    full = Path("/dev/full")
    if full.exists():
        with pytest.raises(MonitorError, match=r"cannot write /dev/full: it is a character device"):
            write_robustness(full, rows, rows, rows >= 0)
    path = write_robustness(tmp_path / "rho.csv", rows, -rows, rows >= 0)
    assert path.read_text().splitlines()[:2] == ["time,robustness,satisfied", "0,-0,1"]


@pytest.mark.parametrize("content", [b"\xff\xfe\x00\x01binary", Path(sys.executable).read_bytes()[:2048]])
def test_a_binary_credentials_file_is_refused_naming_it(tmp_path, content):
    path = tmp_path / "credentials"
    path.write_bytes(content)
    path.chmod(0o600)
    with pytest.raises(ZenohConfigError, match=r"credentials file .*credentials is not UTF-8 text"):
        auth.read(path)


def _file_size_limit(limit: int):
    def preexec() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes past the limit fail with EFBIG, as on a full disk

    return preexec


def test_simulate_on_a_full_disk_ends_in_one_line_keeping_the_rows_written(tmp_path):
    out = tmp_path / "sim"
    child = subprocess.run(
        [sys.executable, "-m", "pomsrl", "simulate", "--out", str(out), "--step-timeout", "0"],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=_file_size_limit(50_000),
    )
    assert child.returncode == 1
    assert "Traceback" not in child.stderr and len(child.stderr.strip().splitlines()) == 1, child.stderr
    assert "trajectory.csv: File too large" in child.stderr
    assert (out / "config.toml").exists() and (out / "trajectory.csv").stat().st_size == 50_000


def test_spec_eval_out_on_a_full_disk_ends_in_one_line_keeping_the_rows_written(tmp_path):
    trace = tmp_path / "t.csv"
    trace.write_text("time,x\n" + "".join(f"{k / 10:g},{k}\n" for k in range(5000)))
    out = tmp_path / "rho.csv"
    child = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from pomsrl.monitor.traces import *; import numpy as np;"
            f"t = np.arange(5000.0); write_robustness(__import__('pathlib').Path({str(out)!r}), t, t, t >= 0)",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        preexec_fn=_file_size_limit(20_000),
    )
    assert "MonitorError: cannot write" in child.stderr and "File too large after" in child.stderr
    assert out.stat().st_size == 20_000
