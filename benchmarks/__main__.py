"""Run the benchmarks one after the other: all of them (``make bench``) or those named.

``python -m benchmarks [NAME ...] [--quick]``. Every module of this folder but the shared ones
(:data:`SHARED`) is a benchmark, found here without a list to keep up to date. Each runs as
``python -m benchmarks.<name> [--quick]`` in a process of its own, so that what one leaves
behind (torch's thread count, which training sets for the whole process; logging levels; Zenoh
sessions) cannot change another's numbers, and the suite measures what a single run does. A
failing benchmark does not stop the others (so one run shows every failure), but makes the
exit status 1. The last table gives each benchmark's wall time, its interpreter start and
imports included (``results/benchmarks.json``, or ``benchmarks-quick.json``).
"""

from __future__ import annotations

import pkgutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from benchmarks.report import argument_parser, write_report

SHARED = frozenset({"report", "__main__"})
"""Modules of this folder that are not benchmarks."""
FOLDER = Path(__file__).resolve().parent


def benchmark_names() -> list[str]:
    """Every benchmark module of this folder, sorted."""
    return sorted(m.name for m in pkgutil.iter_modules([str(FOLDER)]) if m.name not in SHARED)


def main(argv: list[str] | None = None) -> int:
    parser = argument_parser(__doc__)
    parser.prog = "python -m benchmarks"
    parser.add_argument("names", nargs="*", metavar="NAME", help="benchmarks to run (default: all)")
    args = parser.parse_args(argv)
    known = benchmark_names()
    unknown = sorted(set(args.names) - set(known))
    if unknown:
        parser.error(f"no benchmark {', '.join(unknown)} (there are: {', '.join(known)})")
    rows: list[dict[str, Any]] = []
    failed = False
    for name in args.names or known:
        command = [sys.executable, "-m", f"benchmarks.{name}", *(["--quick"] if args.quick else [])]
        started = time.perf_counter()
        code = subprocess.run(command, cwd=FOLDER.parent, check=False).returncode
        failed = failed or code != 0
        status = "ok" if code == 0 else f"FAILED (exit {code})"
        rows.append({"benchmark": name, "wall_s": time.perf_counter() - started, "status": status})
        print(flush=True)
    rows.append({"benchmark": "total", "wall_s": sum(row["wall_s"] for row in rows), "status": ""})
    write_report("benchmarks", rows, quick=args.quick)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
