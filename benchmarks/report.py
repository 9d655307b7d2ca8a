"""Shared output of the benchmarks: a printed table and a JSON file with machine facts."""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

RESULTS_DIR = Path(__file__).resolve().parent / "results"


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


def write_report(name: str, rows: Sequence[Mapping[str, Any]], **extra: Any) -> Path:
    """Print the table and write ``results/<name>.json`` with rows, extras and machine facts."""
    print(f"== {name} ==")
    print(format_table(rows))
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path = RESULTS_DIR / f"{name}.json"
    payload = {"benchmark": name, "machine": machine_facts(), "rows": list(rows), **extra}
    path.write_text(json.dumps(payload, indent=2, default=float))
    print(f"wrote {path}")
    return path
