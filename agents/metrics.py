"""One writer for metrics: JSONL (every row), CSV per kind, TensorBoard scalars.

Kinds: ``train`` (one row per finished training episode), ``eval`` (each periodic evaluation
on the validation seeds) and ``test`` (the held-out evaluation of the chosen policy at the end).
Every row has a "step" key: the environment steps done when it was written. After a resume
from a checkpoint taken at step S, rows written after S by the killed process are dropped
first (files rewritten, TensorBoard events purged from S), so every episode appears exactly
once.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

KINDS = ("train", "eval", "confirm", "test")
TIMING_NAME = "timing.json"
"""Written when a run finishes: its training wall time over every process that trained it, kept
apart from the metrics, which are deterministic per seed."""


class MetricsLog:
    """Append-only metrics of one run folder.

    :param run_dir: the run folder.
    :param keep_until: on resume, the checkpoint's step: rows and TensorBoard events written
        after it are removed; None for a fresh run.
    """

    def __init__(self, run_dir: Path, keep_until: int | None = None) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self.jsonl_path = run_dir / "metrics.jsonl"
        self.csv_paths = {kind: run_dir / f"{kind}.csv" for kind in KINDS}
        self._headers: dict[str, list[str]] = {}  # each CSV's columns, kept so a write reads no file
        rows: list[dict[str, Any]] = []
        if keep_until is not None and self.jsonl_path.exists():
            rows = [row for row in self._rows() if row["step"] <= keep_until]
        self.jsonl_path.write_text("".join(json.dumps(row) + "\n" for row in rows))
        for kind in self.csv_paths:
            self._rewrite_csv(kind, rows)
        purge = None if keep_until is None else keep_until + 1
        self.tensorboard = SummaryWriter(str(run_dir / "tensorboard"), purge_step=purge)

    def write(self, kind: str, step: int, row: Mapping[str, Any]) -> None:
        """Record one row (must contain "step") under ``kind`` (one of :data:`KINDS`)."""
        with self.jsonl_path.open("a") as handle:
            handle.write(json.dumps({"kind": kind, **row}) + "\n")
        header = self._headers[kind]
        if not set(row) <= set(header or row):  # a run resumed by a version that records more columns
            self._rewrite_csv(kind, self._rows())
        else:
            with self.csv_paths[kind].open("a", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=header or list(row), restval="")
                if not header:
                    writer.writeheader()
                    self._headers[kind] = list(row)
                writer.writerow(dict(row))
        for key, value in row.items():
            if isinstance(value, int | float) and not isinstance(value, bool) and key not in ("episode", "step"):
                self.tensorboard.add_scalar(f"{kind}/{key}", value, step)

    def _rows(self) -> list[dict[str, Any]]:
        return [json.loads(line) for line in self.jsonl_path.read_text().splitlines() if line.strip()]

    def _rewrite_csv(self, kind: str, rows: list[dict[str, Any]]) -> None:
        """Write ``kind``'s CSV from the metrics rows, with every column any of its rows has (empty
        where a row lacks one): rows written by two versions of a resumed run stay under their names."""
        kept = [{k: v for k, v in row.items() if k != "kind"} for row in rows if row["kind"] == kind]
        fields = list(dict.fromkeys(key for row in kept for key in row))
        self._headers[kind] = fields
        with self.csv_paths[kind].open("w", newline="") as handle:
            if kept:
                writer = csv.DictWriter(handle, fieldnames=fields, restval="")
                writer.writeheader()
                writer.writerows(kept)

    def flush(self) -> None:
        self.tensorboard.flush()

    def close(self) -> None:
        self.tensorboard.close()


def write_timing(run_dir: Path, train_s: float, steps: int) -> None:
    """Record how long the run took to train (a sweep's cost per run reads it)."""
    (run_dir / TIMING_NAME).write_text(json.dumps({"train_s": train_s, "steps": steps}))


def training_seconds(run_dir: Path) -> float | None:
    """The run's recorded training wall time; None for a run that has not finished (or was
    trained before runs recorded it)."""
    path = run_dir / TIMING_NAME
    return float(json.loads(path.read_text())["train_s"]) if path.exists() else None
