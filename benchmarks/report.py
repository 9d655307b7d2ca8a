"""What every benchmark shares: its sizes (full and quick), its command line, its output.

Output is a printed table and a JSON file with machine facts; :class:`Size` and
:func:`argument_parser` are the one quick/full mechanism (see the package docstring).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

RESULTS_DIR = Path(__file__).resolve().parent / "results"

T = TypeVar("T")


@dataclass(frozen=True)
class Size(Generic[T]):
    """One size of a benchmark (steps, repeats, a list of cases), its full and quick value together.

    A benchmark declares each size once with both values and picks with ``SIZE(quick)``, so the
    quick run goes through exactly the code of the full run: no quick-only branch can drift.
    """

    full: T
    quick: T

    def __call__(self, quick: bool) -> T:
        return self.quick if quick else self.full


def argument_parser(doc: str | None) -> argparse.ArgumentParser:
    """The command line of ``python -m benchmarks.<name>``: ``--quick`` (and the module's own options).

    ``--quick`` here and in ``python -m benchmarks --quick`` mean the same, so a benchmark run
    alone measures what the whole suite measures.
    """
    parser = argparse.ArgumentParser(
        description=(doc or "").split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="small sizes: a check that it runs, not a measurement")
    return parser


def results_path(name: str, quick: bool) -> Path:
    """``results/<name>.json``, or ``results/<name>-quick.json`` for a quick run.

    Quick results go to their own file so that CI's quick run never overwrites the full numbers
    the docs quote.
    """
    return RESULTS_DIR / f"{name}-quick.json" if quick else RESULTS_DIR / f"{name}.json"


def machine_facts() -> dict[str, Any]:
    """What a reader needs to compare numbers across runs."""
    return {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpus": os.cpu_count(),
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def format_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """Render rows (dicts with the same keys) as an aligned text table."""
    if not rows:
        return "(no rows)"
    columns = list(rows[0].keys())

    def cell(value: Any) -> str:
        if isinstance(value, float):
            return f"{value:.4g}"
        return str(value)

    texts = [[cell(row.get(c, "")) for c in columns] for row in rows]
    widths = [max(len(c), *(len(t[i]) for t in texts)) for i, c in enumerate(columns)]
    lines = ["  ".join(c.rjust(w) for c, w in zip(columns, widths))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(t.rjust(w) for t, w in zip(text, widths)) for text in texts]
    return "\n".join(lines)


def write_report(name: str, rows: Sequence[Mapping[str, Any]], *, quick: bool, **extra: Any) -> Path:
    """Print the table and write :func:`results_path` with rows, extras, machine facts and ``quick``.

    ``quick`` is required so that no benchmark can write a quick run's numbers as if full.
    """
    print(f"== {name}{' (quick)' if quick else ''} ==")
    print(format_table(rows))
    path = results_path(name, quick)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"benchmark": name, "quick": quick, "machine": machine_facts(), "rows": list(rows), **extra}
    path.write_text(json.dumps(payload, indent=2, default=float))
    print(f"wrote {path}")
    return path
