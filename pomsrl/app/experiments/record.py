"""An experiment's record: the few small files of its folder that the results page is made of.

A comparison at the shipped budget costs hours of two cores, and its folder (checkpoints,
replay buffers, every episode's metrics) is too large to keep in the repository; a machine
that is lost loses it. The page reads only a handful of its files, though: the summary, the
configuration, two figures and each run's wall time. ``pomsrl experiment report`` copies those
into a record beside the page (``docs/results/data/NAME/``), and a record is an experiment
folder to the report: the page regenerates from the records alone, identically, and a new
experiment's section can be added to a page whose older experiments ran elsewhere.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

SOURCE_NAME = "source.json"
"""Written into a record: the folder the experiment ran in (the page's commands name it) and
its runs' wall times (a run's share of one core, for the full-scale estimate)."""

DISTURBANCE_FIGURES = ("fig6_gaps.png", "fig7_monitoring.png")
COMPARE_FIGURES = ("fig8_returns.png", "fig_safety.png")
DISTURBANCE_FILES = ("summary.json", "config.json", *DISTURBANCE_FIGURES)
COMPARE_FILES = ("summary.json", "compare.json", *COMPARE_FIGURES)


@dataclass(frozen=True)
class Record:
    """A kept record, read once: where it lies, the folder the experiment ran in, its runs'
    wall times (a run's share of one core, seconds), its summary and its configuration."""

    path: Path
    folder: Path
    walls: list[float]
    summary: dict
    config: dict


def keep_record(folder: Path, names: Sequence[str], record: Path) -> Record:
    """Copy ``names`` (those that exist) and the source of ``folder`` into ``record``, which then
    holds exactly them; ``folder`` may be ``record`` itself (the page regenerated from its
    records) or another record (its source carries over). ``names`` starts with the summary and
    the configuration."""
    source = _source(folder)  # a record's own source.json when folder is record
    if folder.resolve() != record.resolve():
        record.mkdir(parents=True, exist_ok=True)
        for name in names:
            if (folder / name).exists():
                shutil.copyfile(folder / name, record / name)
            else:
                (record / name).unlink(missing_ok=True)  # not left over from an earlier record of this name
        (record / SOURCE_NAME).write_text(json.dumps(source, indent=2) + "\n")
    summary, config = (json.loads((record / name).read_text()) for name in names[:2])
    return Record(record, Path(source["folder"]), [float(wall) for wall in source["walls"]], summary, config)


def _source(folder: Path) -> dict:
    """What :data:`SOURCE_NAME` says of ``folder``: read from it if it is a record, else measured."""
    if (folder / SOURCE_NAME).exists():
        return json.loads((folder / SOURCE_NAME).read_text())
    # a pack's members each record the pack's wall time: one member's share of the core is 1/pack of it
    records = [json.loads(done.read_text()) for done in sorted(folder.glob("*/seed-*/done.json"))]
    return {"folder": str(folder), "walls": [record["wall_s"] / record.get("pack", 1) for record in records]}
