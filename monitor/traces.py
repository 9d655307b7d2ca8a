"""Read recorded traces (CSV with a header row, or .npz) for offline evaluation."""

from __future__ import annotations

import csv
import math
import zipfile
from collections import Counter
from pathlib import Path

import numpy as np

from pomsrl.monitor.errors import MonitorError, SignalError
from pomsrl.paths import REGULAR_FILE, file_kind, read_text

TIME_COLUMNS = ("time", "t")


MAX_COLUMNS = 10_000
"""Most signals a trace may have (a header row longer than this is not a trace)."""
MAX_TRACE_BYTES = 1024 * 2**20
"""Largest trace file read: 1 GiB."""


def load_trace(path: Path) -> dict[str, np.ndarray]:
    """Columns of a ``trajectory.csv`` (as ``pomsrl simulate`` writes) or ``.npz`` file.

    Refused, naming file, line and column: a path that is not a regular file (a FIFO or a device
    would hang), a file over MAX_TRACE_BYTES or with more than MAX_COLUMNS columns, a file that
    is not UTF-8 text, a duplicate column name (which one would be meant?), and a number beyond
    the doubles (``1e400``: the spec parser refuses it too, and reading it as inf would report a
    violation that is not there). An empty cell is NaN (refused later by the monitor's NaN
    policy); a UTF-8 BOM is skipped. An .npz must hold 1-D numeric arrays of one length.
    Reading is linear in the file's size.
    """
    if path.suffix == ".npz":
        return _load_npz(path)
    text = read_text(path, "trace file", SignalError, max_bytes=MAX_TRACE_BYTES)
    lines = text.splitlines()
    reader = csv.reader(lines)
    header = [name.strip() for name in next(reader, [])]
    if not header or not any(header):
        raise SignalError(f"{path} is empty; expected a header row of signal names")
    if len(header) > MAX_COLUMNS:
        raise SignalError(f"{path}:1: {len(header)} columns; a trace may have at most {MAX_COLUMNS} signals")
    duplicates = sorted(name for name, count in Counter(header).items() if count > 1)
    if duplicates:
        raise SignalError(f"{path}:1: column(s) {', '.join(map(repr, duplicates))} appear more than once")
    rows = []
    for line, row in enumerate(reader, start=2):
        if len(row) != len(header):
            raise SignalError(f"{path}:{line}: {len(row)} values for {len(header)} columns")
        rows.append([_cell(x, path, line, header[i]) for i, x in enumerate(row)])
    table = np.array(rows, dtype=float).reshape(-1, len(header))
    return {name: table[:, i] for i, name in enumerate(header)}


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    kind = file_kind(path)
    if kind is None:
        raise SignalError(f"trace file {path} does not exist")
    if kind != REGULAR_FILE:
        raise SignalError(f"trace file {path} is {kind}, not a regular file; give the path of a file")
    if path.stat().st_size > MAX_TRACE_BYTES:
        raise SignalError(f"trace file {path} is larger than {MAX_TRACE_BYTES / 2**20:g} MiB")
    columns: dict[str, np.ndarray] = {}
    try:
        with np.load(path, allow_pickle=False) as data:
            if len(data.files) > MAX_COLUMNS:
                raise SignalError(f"{path}: {len(data.files)} arrays; a trace may have at most {MAX_COLUMNS} signals")
            for key in data.files:
                array = data[key]
                if array.dtype.kind not in "biuf":
                    raise SignalError(
                        f"{path}: array {key!r} holds {array.dtype} values, not numbers; a trace's arrays are numeric"
                    )
                if array.ndim != 1:
                    raise SignalError(f"{path}: array {key!r} has shape {array.shape}; a trace's arrays are 1-D")
                columns[key] = np.asarray(array, dtype=float)
    except SignalError:
        raise
    except ValueError as error:  # object arrays (they would need pickle), a malformed array header
        if "allow_pickle" in str(error):
            raise SignalError(
                f"{path} holds an array of Python objects: loading it would need pickle, which can run code, so it "
                "is not read; a trace's arrays are numeric (save them with a float dtype)"
            ) from None
        raise SignalError(f"{path} cannot be read as a trace: {error}") from None
    except (OSError, EOFError, zipfile.BadZipFile, KeyError) as error:
        raise SignalError(f"{path} is not a readable .npz file ({error}); it is corrupt or of another kind") from None
    lengths = {key: len(column) for key, column in columns.items()}
    if len(set(lengths.values())) > 1:
        listed = ", ".join(f"{key}: {length}" for key, length in lengths.items())
        raise SignalError(
            f"{path}: the arrays have different lengths ({listed}); a trace has one sample of every signal per step"
        )
    return columns


def write_robustness(path: Path, times: np.ndarray, rho: np.ndarray, satisfied: np.ndarray) -> Path:
    """Write ``time,robustness,satisfied`` per sample as CSV (``spec eval --out``).

    Refused before anything is written: a path that exists and is not a regular file
    (``/proc/version``, a device, a folder). A failed write (a full disk, a file size limit)
    raises :class:`~pomsrl.monitor.errors.MonitorError` saying how far it got; the rows written
    before stay in the file.
    """
    kind = file_kind(path)
    if kind is not None and kind != REGULAR_FILE:
        raise MonitorError(f"cannot write {path}: it is {kind}, not a regular file; choose another --out")
    table = np.column_stack([times, rho, np.asarray(satisfied, dtype=float)])
    written = 0
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w") as handle:
            handle.write("time,robustness,satisfied\n")
            for row in table:
                handle.write(",".join(format(float(value), ".17g") for value in row) + "\n")
                written += 1
    except OSError as error:
        raise MonitorError(
            f"cannot write {path}: {error.strerror or error} after {written} of {len(table)} rows (kept in the "
            "file); free space or choose another --out"
        ) from None
    return path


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
