"""Cost of evaluating one safe distance per monitor step, every evaluator side by side.

Rows: the compiled fast path (scalar entry, and per element of a 10^5 batch), the CasADi
Function call it replaces, and the numpy closed form (scalar and batch). Run with
``python -m benchmarks.safe_distance_eval [--quick]``.
"""

from __future__ import annotations

import timeit

import numpy as np

from benchmarks.report import Size, argument_parser, write_report
from pomsrl.carfollowing.safety import SafeDistanceParams, safe_distance_signals, signal_function
from pomsrl.monitor.safety.closed_form import closed_form_distance

BATCH = 100_000
CALLS = Size(full=1.0, quick=0.05)
"""Fraction of each row's full number of calls per timed run (best of five runs)."""


def _per_call_us(function, number: int, repeat: int = 5) -> float:
    """Best of ``repeat`` runs, in microseconds per call (best: least disturbed by other load)."""
    return min(timeit.repeat(function, number=number, repeat=repeat)) / number * 1e6


def main(quick: bool = False) -> None:
    def calls(full: int) -> int:
        return max(1, round(full * CALLS(quick)))

    params = SafeDistanceParams.uniform(8.0, eps_v=0.5, eps_d=0.5)
    fast = {s.name: s.function for s in safe_distance_signals(params)}["d_f_safe"]
    reference = signal_function(params, "d_f_safe")
    pair = params.pair("d_f_safe")
    limits = (pair.t_react, pair.a_react, pair.b_follow, pair.b_lead, pair.eps_v, pair.eps_d)
    rng = np.random.default_rng(0)
    v, v_f = rng.uniform(0, 40, BATCH), rng.uniform(0, 40, BATCH)
    if not np.allclose(fast(v, v_f), closed_form_distance(v, v_f, *limits)):
        raise RuntimeError("compiled d_f_safe disagrees with the closed form; run tests/safety first")
    empty = _per_call_us(lambda: None, calls(200_000))
    rows = [
        {
            "evaluator": "compiled C, scalar call",
            "us_per_step": _per_call_us(lambda: fast(23.0, 17.0), calls(200_000)),
        },
        {
            "evaluator": "compiled C, per element of 1e5 batch",
            "us_per_step": _per_call_us(lambda: fast(v, v_f), calls(10)) / BATCH,
        },
        {
            "evaluator": "CasADi Function call",
            "us_per_step": _per_call_us(lambda: reference(23.0, 17.0), calls(5_000)),
        },
        {
            "evaluator": "numpy closed form, scalar",
            "us_per_step": _per_call_us(lambda: closed_form_distance(23.0, 17.0, *limits), calls(5_000)),
        },
        {
            "evaluator": "numpy closed form, per element of 1e5 batch",
            "us_per_step": _per_call_us(lambda: closed_form_distance(v, v_f, *limits), calls(10)) / BATCH,
        },
    ]
    base = rows[0]["us_per_step"]
    for row in rows:
        row["vs_compiled_scalar"] = row["us_per_step"] / base
    write_report("safe_distance_eval", rows, quick=quick, empty_lambda_us=empty, batch=BATCH)


if __name__ == "__main__":
    main(**vars(argument_parser(__doc__).parse_args()))
