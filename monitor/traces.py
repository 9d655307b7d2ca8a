"""Read recorded traces (CSV with a header row, or .npz) for offline evaluation."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from pomsrl.monitor.errors import SignalError

TIME_COLUMNS = ("time", "t")


def load_trace(path: Path) -> dict[str, np.ndarray]:
    """Columns of a ``trajectory.csv`` (as ``pomsrl simulate`` writes) or ``.npz`` file.

    Refused, naming file, line and column: a file that is not UTF-8 text, a duplicate column
    name (which one would be meant?), and a number beyond the doubles (``1e400``: the spec
    parser refuses it too, and reading it as inf would report a violation that is not there).
    An empty cell is NaN (refused later by the monitor's NaN policy); a UTF-8 BOM is skipped.
    """
    if not path.exists():
        raise SignalError(f"trace file {path} does not exist")
    if path.suffix == ".npz":
        with np.load(path) as data:
            return {key: np.asarray(data[key], dtype=float) for key in data.files}
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as error:
        raise SignalError(
            f"{path} is not UTF-8 text (byte {error.start}: {error.reason}); a trace is a CSV file with a "
            "header row of signal names (save it as UTF-8), or a .npz file"
        ) from None
    reader = csv.reader(text.splitlines())
    header = [name.strip() for name in next(reader, [])]
    if not header or not any(header):
        raise SignalError(f"{path} is empty; expected a header row of signal names")
    duplicates = sorted({name for name in header if header.count(name) > 1})
    if duplicates:
        raise SignalError(f"{path}:1: column(s) {', '.join(map(repr, duplicates))} appear more than once")
    rows = []
    for line, row in enumerate(reader, start=2):
        if len(row) != len(header):
            raise SignalError(f"{path}:{line}: {len(row)} values for {len(header)} columns")
        rows.append([_cell(x, path, line, header[i]) for i, x in enumerate(row)])
    table = np.array(rows, dtype=float).reshape(-1, len(header))
    return {name: table[:, i] for i, name in enumerate(header)}


_INFINITE = {"inf", "+inf", "-inf", "infinity", "+infinity", "-infinity"}


def _cell(text: str, path: Path, line: int, column: str) -> float:
    if not text.strip():
        return math.nan
    try:
        value = float(text)
    except ValueError:
        raise SignalError(f"{path}:{line}: column {column!r}: {text!r} is not a number") from None
    if math.isinf(value) and text.strip().lower() not in _INFINITE:
        raise SignalError(
            f"{path}:{line}: column {column!r}: {text.strip()} is beyond the range of doubles (about 1.8e308)"
        )
    return value


def time_column(trace: dict[str, np.ndarray]) -> np.ndarray | None:
    """The trace's time stamps, if it has a ``time`` (or ``t``) column."""
    for name in TIME_COLUMNS:
        if name in trace:
            return trace[name]
    return None


def infer_dt(trace: dict[str, np.ndarray]) -> float:
    """The constant sampling step of the time column (SignalError if absent or uneven)."""
    times = time_column(trace)
    if times is None or len(times) < 2:
        raise SignalError("cannot infer dt: the trace has no 'time' column with two samples; pass --dt")
    dt = float(times[1] - times[0])  # the first step; every other must equal it
    check_time_column(times, dt)
    return dt


def check_time_column(times: np.ndarray, dt: float) -> None:
    """Refuse a time column that is not ``t_0 + k*dt``: reversed, repeated, uneven or another dt.

    Why: the monitor's windows count samples, so a trace whose samples are not dt apart would
    be evaluated over other intervals than the formula says, without any error.
    """
    if len(times) < 2:
        return
    if not np.isfinite(times).all():
        raise SignalError(f"time column holds NaN or infinite values (line {int(np.argmin(np.isfinite(times))) + 2})")
    steps = np.diff(times)
    bad = np.flatnonzero(steps <= 0)
    if len(bad):
        k = int(bad[0])
        raise SignalError(
            f"time column is not increasing: line {k + 3} has t = {times[k + 1]:g} s after {times[k]:g} s; "
            "sort the trace or fix its time stamps"
        )
    tolerance = 1e-9 * max(1.0, abs(dt)) + 1e-12
    uneven = np.flatnonzero(np.abs(steps - dt) > max(tolerance, 1e-6 * dt))
    if len(uneven):
        k = int(uneven[0])
        raise SignalError(
            f"time column is not sampled every dt = {dt:g} s: line {k + 3} is {steps[k]:g} s after the one before "
            f"(steps {steps.min():g} .. {steps.max():g} s); pass the trace's own step as --dt or resample it"
        )
