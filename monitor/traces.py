"""Read recorded traces (CSV with a header row, or .npz) for offline evaluation."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from pomsrl.monitor.errors import SignalError

TIME_COLUMNS = ("time", "t")


def load_trace(path: Path) -> dict[str, np.ndarray]:
    """Columns of a ``trajectory.csv`` (as ``pomsrl simulate`` writes) or ``.npz`` file."""
    if not path.exists():
        raise SignalError(f"trace file {path} does not exist")
    if path.suffix == ".npz":
        with np.load(path) as data:
            return {key: np.asarray(data[key], dtype=float) for key in data.files}
    with path.open(newline="") as handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if not header:
            raise SignalError(f"{path} is empty; expected a header row of signal names")
        rows = []
        for line, row in enumerate(reader, start=2):
            if len(row) != len(header):
                raise SignalError(f"{path}:{line}: {len(row)} values for {len(header)} columns")
            try:
                rows.append([float(x) if x.strip() else np.nan for x in row])
            except ValueError as error:
                raise SignalError(f"{path}:{line}: not a number ({error})") from None
    table = np.array(rows, dtype=float).reshape(-1, len(header))
    return {name.strip(): table[:, i] for i, name in enumerate(header)}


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
    steps = np.diff(times)
    dt = float(np.median(steps))
    if dt <= 0 or np.max(np.abs(steps - dt)) > 1e-9 * max(1.0, abs(dt)) + 1e-12:
        raise SignalError(
            f"time column is not evenly sampled (steps {steps.min():g} .. "
            f"{steps.max():g} s); pass --dt or resample the trace"
        )
    return dt
