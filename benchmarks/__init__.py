"""Benchmarks: each module measures one thing side by side and writes a JSON report.

Run all with ``python -m benchmarks`` (``make bench``), some with ``python -m benchmarks NAME ...``,
or one with ``python -m benchmarks.<name>``. Reports land in ``benchmarks/results/<name>.json``
(gitignored) and the runner's wall time per benchmark in ``results/benchmarks.json``.

Quick mode: ``--quick`` on any of these (``make bench-quick``, part of ``make test``) runs every
benchmark through the same code at small sizes, about a minute for all of them on 2 cores: a
check that each still runs, not a measurement. Every size is declared once with both values,
``STEPS = Size(full=20_000, quick=1_000)`` (:class:`benchmarks.report.Size`), and each module's
``main(quick: bool = False)`` picks with ``STEPS(quick)``. A quick run prints the same tables
and writes ``results/<name>-quick.json``, so it never overwrites the full numbers the docs quote;
every report also says ``"quick": true`` or ``false``.

A new benchmark is a module here with ``main(quick: bool = False)`` that calls
``write_report(..., quick=quick)``; the runner finds it by itself and
``tests/test_benchmarks_quick.py`` checks both.
"""
