"""Recording a run into memory and writing it as a run folder (CSV, .npz).

The recorder pre-allocates one row per communication step, so recording costs one row copy
per step; a run that ends early (collision, failed FMU) keeps exactly the rows it reached.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np


class Recorder:
    """Rows of ``time, actions..., signals...``; column names fixed at construction."""

    def __init__(self, action_names: Sequence[str], signal_names: Sequence[str], capacity: int) -> None:
        self.columns = ("time", *action_names, *signal_names)
        self._n_actions = len(action_names)
        self._rows = np.full((capacity, len(self.columns)), np.nan)
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def append(self, time: float, action: Sequence[float], signals: Sequence[float]) -> None:
        """Record one sample; ``action`` is the action applied to reach it (NaN for the first)."""
        if self._count == len(self._rows):  # longer than planned: grow rather than lose data
            self._rows = np.concatenate([self._rows, np.full_like(self._rows, np.nan)])
        row = self._rows[self._count]
        row[0] = time
        row[1 : 1 + self._n_actions] = action
        row[1 + self._n_actions :] = signals
        self._count += 1

    def column(self, name: str) -> np.ndarray:
        """One recorded column by name (a view, trimmed to the recorded rows)."""
        return self._rows[: self._count, self.columns.index(name)]

    def as_dict(self) -> dict[str, np.ndarray]:
        return {name: self.column(name) for name in self.columns}

    def save(self, out_dir: Path) -> tuple[Path, Path]:
        """Write ``trajectory.csv`` and ``trajectory.npz`` into ``out_dir``."""
        out_dir.mkdir(parents=True, exist_ok=True)
        csv_path, npz_path = out_dir / "trajectory.csv", out_dir / "trajectory.npz"
        with csv_path.open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(self.columns)
            writer.writerows(self._rows[: self._count].tolist())
        np.savez(npz_path, **self.as_dict())  # type: ignore[arg-type]  # numpy's stub matches **arrays against allow_pickle: bool
        return csv_path, npz_path


def load_trajectory(path: Path) -> dict[str, np.ndarray]:
    """Read a ``trajectory.csv`` (or ``.npz``) back into columns."""
    if path.suffix == ".npz":
        with np.load(path) as data:
            return {key: data[key] for key in data.files}
    with path.open() as handle:
        reader = csv.reader(handle)
        header = next(reader)
        rows = np.array([[float(x) for x in row] for row in reader], dtype=float).reshape(-1, len(header))
    return {name: rows[:, i] for i, name in enumerate(header)}
