"""Run the benchmarks one after the other: all of them (``make bench``) or those named.

``python -m benchmarks [NAME ...] [--quick]``. Every module of this folder but the shared ones
(:data:`SHARED`) is a benchmark, found here without a list to keep up to date. Each runs as
``python -m benchmarks.<name> [--quick]`` in a process of its own, so that what one leaves
behind (torch's thread count, which training sets for the whole process; logging levels; Zenoh
sessions) cannot change another's numbers, and the suite measures what a single run does. A
failing benchmark does not stop the others (so one run shows every failure), but makes the
exit status 1. The last table gives each benchmark's wall time, its interpreter start and
imports included (``results/benchmarks.json``, or ``benchmarks-quick.json``).

``--jobs N`` runs N benchmarks at once; each one's output is printed whole, in the suite's order,
once it has ended, and the total is the suite's elapsed time. Their timings
then share the cores, so this is for a check that every benchmark runs (CI's ``make
bench-quick``, where it halves the suite's time on two cores), not for numbers to report.
"""

from __future__ import annotations

import pkgutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from benchmarks.report import argument_parser, write_report

SHARED = frozenset({"report", "__main__"})
"""Modules of this folder that are not benchmarks."""
FOLDER = Path(__file__).resolve().parent


def benchmark_names() -> list[str]:
    """Every benchmark module of this folder, sorted."""
    return sorted(m.name for m in pkgutil.iter_modules([str(FOLDER)]) if m.name not in SHARED)


def _run(name: str, quick: bool, capture: bool) -> tuple[dict[str, Any], str]:
    """Run one benchmark in a process of its own: its row, and its output when ``capture``."""
    command = [sys.executable, "-m", f"benchmarks.{name}", *(["--quick"] if quick else [])]
    started = time.perf_counter()
    try:
        done = subprocess.run(
            command,
            cwd=FOLDER.parent,
            check=False,
            stdout=subprocess.PIPE if capture else None,
            stderr=subprocess.STDOUT if capture else None,
            text=True,
            errors="replace",
        )
        status, output = "ok" if done.returncode == 0 else f"FAILED (exit {done.returncode})", done.stdout or ""
    except OSError as error:  # it could not start: a failure of this benchmark, not of the suite
        status, output = f"FAILED ({error})", ""
    return {"benchmark": name, "wall_s": time.perf_counter() - started, "status": status}, output


def main(argv: list[str] | None = None) -> int:
    parser = argument_parser(__doc__)
    parser.prog = "python -m benchmarks"
    parser.add_argument("names", nargs="*", metavar="NAME", help="benchmarks to run (default: all)")
    parser.add_argument(
        "--jobs",
        type=int,
        default=1,
        metavar="N",
        help="benchmarks run at once (default 1; more share the cores: a check that they run, not a measurement)",
    )
    args = parser.parse_args(argv)
    known = benchmark_names()
    unknown = sorted(set(args.names) - set(known))
    if unknown:
        parser.error(f"no benchmark {', '.join(unknown)} (there are: {', '.join(known)})")
    if args.jobs < 1:
        parser.error(f"--jobs takes a count of 1 or more, got {args.jobs}")
    names = args.names or known
    capture = args.jobs > 1  # output of benchmarks running at once would interleave line by line
    started = time.perf_counter()
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        rows = []
        for row, output in pool.map(lambda name: _run(name, args.quick, capture), names):
            print(output, flush=True)
            rows.append(row)
    failed = any(row["status"] != "ok" for row in rows)
    rows.append({"benchmark": "total", "wall_s": time.perf_counter() - started, "status": ""})
    write_report("benchmarks", rows, quick=args.quick)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
