"""Recording a run into memory and writing it as a run folder (CSV, .npz).

The recorder pre-allocates one row per communication step, so recording costs one row copy
per step; a run that ends early (collision, failed FMU) keeps exactly the rows it reached.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np


class Recorder:
    """Rows of ``time, actions..., signals...``; column names fixed at construction."""

    def __init__(
        self, action_names: Sequence[str], signal_names: Sequence[str], capacity: int, spill: Path | None = None
    ) -> None:
        self.columns = ("time", *action_names, *signal_names)
        self._n_actions = len(action_names)
        self.spill = spill
        if spill is None:
            self._rows = np.full((capacity, len(self.columns)), np.nan)
        else:  # rows land in the page cache as they are written: they outlive a crash of this process
            spill.with_suffix(".json").write_text(json.dumps(self.columns))
            mapped = np.lib.format.open_memmap(spill, mode="w+", dtype=float, shape=(capacity, len(self.columns)))
            with spill.open("r+b") as handle:  # the blocks now: a full disk would kill the process at a page write
                try:
                    os.posix_fallocate(handle.fileno(), 0, mapped.offset + mapped.nbytes)
                except OSError as error:
                    raise OSError(error.errno, error.strerror, str(spill)) from error
            mapped[:] = np.nan
            # a plain array over the same pages: indexing a np.memmap builds a memmap object per row (~8 us)
            self._rows = mapped.view(np.ndarray)
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def append(self, time: float, action: Sequence[float], signals: Sequence[float]) -> None:
        """Record one sample and the action applied over the step that starts at it.

        The final sample, where no step follows, repeats the last applied action
        (:func:`pomsrl.cosim.simulate.run_episode` states the convention).
        """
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
        with _naming(csv_path), csv_path.open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(self.columns)
            writer.writerows(self._rows[: self._count].tolist())
        with _naming(npz_path):
            np.savez(npz_path, **self.as_dict())  # type: ignore[arg-type]  # numpy's stub matches **arrays against allow_pickle: bool
        return csv_path, npz_path

    def discard_spill(self) -> None:
        """Remove the spill file once the trajectory is saved the normal way."""
        if self.spill is not None:
            rows = self._rows
            self._rows = np.array(rows)  # off the mapping before the file goes
            del rows
            self.spill.unlink(missing_ok=True)
            self.spill.with_suffix(".json").unlink(missing_ok=True)
            self.spill = None


@contextmanager
def _naming(path: Path) -> Iterator[None]:
    """A failed write (a full disk's ENOSPC or EFBIG names no file) raised naming ``path``."""
    try:
        yield
    except OSError as error:
        if error.filename is not None:
            raise
        raise OSError(error.errno, error.strerror, str(path)) from error


def recover(spill: Path, out_dir: Path) -> int:
    """Write ``trajectory.csv``/``.npz`` from the spill file of a process that died; returns the rows.

    The rows recorded are those whose time is set (a row is written whole before the next step).
    """
    if not spill.exists():
        return 0
    columns = json.loads(spill.with_suffix(".json").read_text())
    rows = np.load(spill, mmap_mode="r")
    count = int(np.argmax(np.isnan(rows[:, 0]))) if np.isnan(rows[:, 0]).any() else len(rows)
    recorder = Recorder((), columns[1:], 0)  # the same column names; never appended to
    recorder._rows = np.array(rows[:count])
    recorder._count = count
    recorder.save(out_dir)
    del rows
    spill.unlink(missing_ok=True)
    spill.with_suffix(".json").unlink(missing_ok=True)
    return count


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
