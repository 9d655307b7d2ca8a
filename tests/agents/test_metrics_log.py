"""The metrics log of a run folder: CSV columns that stay under their names when a run is resumed
by a version that records another set of columns."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from pomsrl.agents.metrics import MetricsLog


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_a_resumed_run_that_records_a_new_column_keeps_every_row_under_its_names(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    old = MetricsLog(tmp_path)
    old.write("eval", 100, {"step": 100, "return_mean": 1.5, "collisions": 2.0})
    old.write("eval", 200, {"step": 200, "return_mean": 2.5, "collisions": 1.0})
    old.close()
    resumed = MetricsLog(tmp_path, keep_until=200)  # a newer version counts terminations too
    rewrite = resumed._rewrite_csv
    resumed.write("eval", 300, {"step": 300, "return_mean": 3.5, "terminations": 0.0, "collisions": 0.0})
    rewrites = []
    monkeypatch.setattr(resumed, "_rewrite_csv", lambda *args: rewrites.append(args) or rewrite(*args))
    resumed.write("eval", 400, {"step": 400, "return_mean": 4.5, "terminations": 1.0, "collisions": 0.0})
    resumed.write("eval", 500, {"step": 500, "return_mean": 5.5})  # fewer columns: appended, the rest empty
    assert rewrites == []  # the header has every column already: rows append under it
    resumed.close()
    rows = _csv(tmp_path / "eval.csv")
    assert [row["step"] for row in rows] == ["100", "200", "300", "400", "500"]
    assert [row["return_mean"] for row in rows] == ["1.5", "2.5", "3.5", "4.5", "5.5"]
    assert [row["terminations"] for row in rows] == ["", "", "0.0", "1.0", ""]
    assert [row["collisions"] for row in rows] == ["2.0", "1.0", "0.0", "0.0", ""]
    again = MetricsLog(tmp_path, keep_until=300)  # resumed once more, from a checkpoint between them
    again.close()
    assert [row["terminations"] for row in _csv(tmp_path / "eval.csv")] == ["", "", "0.0"]
    lines = (tmp_path / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(line)["step"] for line in lines] == [100, 200, 300]


def test_rows_of_one_version_append_without_rewriting(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    log = MetricsLog(tmp_path)
    rewrites = []
    monkeypatch.setattr(log, "_rewrite_csv", lambda *args: rewrites.append(args))
    for step in (1, 2, 3):
        log.write("train", step, {"episode": step, "step": step, "return": float(step)})
    log.close()
    assert rewrites == []
    assert (tmp_path / "train.csv").read_text().splitlines() == ["episode,step,return", "1,1,1.0", "2,2,2.0", "3,3,3.0"]
    assert (tmp_path / "eval.csv").read_text() == ""
