"""Benchmarks: each module measures one thing side by side and writes a JSON report.

Run all with ``python -m benchmarks`` (``make bench``) or one with
``python -m benchmarks.<name>``. Reports land in ``benchmarks/results/<name>.json``.
"""
