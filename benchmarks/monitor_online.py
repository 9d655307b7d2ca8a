"""Per-sample cost of online pSTL robustness: pomsrl vs rtamt vs reelay, side by side.

Specs (window T in samples, dt = 1):
  default  historically[0,T]((a > 0) and once[0,T](b > 0))     (the paper's formula 16)
  since    historically[0,T]((a > 0) since[0,T] (b > 0))
For each T in 10, 100, 1000, 10000 (``--quick``: 10 and 1000) the table gives microseconds per sample for
pomsrl's OnlineMonitor.update(dict), pomsrl's offline evaluate (per sample of a long
trace), pomsrl's BatchMonitor at N = 64 (per monitor-sample), the milliseconds to build an
OnlineMonitor and drop it (what the monitor service pays for an episode its pool cannot
serve), rtamt's discrete-time
online monitor and reelay's discrete-timed robustness monitor. pomsrl runs past 2T
samples first so every window is full. rtamt's timed operators rescan their window
every sample (O(T) for once, O(T^2) for since); a cell is skipped ("-") when its cost,
extrapolated from the previous window, exceeds the time budget. A second table prices the
derived safe distances of the case study's default spec: precomputed, inlined
ExpressionSignals, and pomsrl.carfollowing.safety's compiled C.
Run: ``python -m benchmarks.monitor_online [--quick]``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np

from benchmarks.report import Size, argument_parser, write_report

WINDOWS = Size(full=(10, 100, 1000, 10_000), quick=(10, 1000))
SPECS = {
    "default": "historically[0, {T}]((a > 0) and once[0, {T}](b > 0))",
    "since": "historically[0, {T}]((a > 0) since[0, {T}] (b > 0))",
}
RTAMT = {
    "default": "out = historically[0:{T}]((a > 0) and once[0:{T}](b > 0))",
    "since": "out = historically[0:{T}]((a > 0) since[0:{T}] (b > 0))",
}
REELAY = {
    "default": "historically[0:{T}]({{a > 0}} and once[0:{T}]{{b > 0}})",
    "since": "historically[0:{T}]({{a > 0}} since[0:{T}] {{b > 0}})",
}
RTAMT_GROWTH = {"default": 1, "since": 2}
"""rtamt's cost per sample grows as T to this power (see above): what the skip extrapolates with."""
BATCH = 64
BUDGET_S = Size(full=2.0, quick=0.1)
"""Most seconds spent timing one slow third-party cell."""
TRACE = Size(full=300_000, quick=20_000)
"""Samples of the trace beyond the 2T warm-up of the largest window."""
ONLINE = Size(full=(7, 30_000), quick=(2, 3_000))
"""Rounds and samples per round of each OnlineMonitor cell."""
DERIVED = Size(full=(5, 30_000), quick=(2, 3_000))
"""Rounds and samples per round of each row of the derived table."""
OFFLINE_REPEATS = Size(full=3, quick=1)
BATCH_STEPS = Size(full=2_000, quick=200)
"""Timed BatchMonitor steps per repeat."""
REELAY_SAMPLES = Size(full=20_000, quick=2_000)
START_REPEATS = Size(full=5, quick=2)


def _signals(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    # slowly varying signals so that verdicts change and deques hold several elements
    a = np.sin(np.arange(n) / 50.0) + 0.3 * rng.normal(size=n)
    b = np.cos(np.arange(n) / 70.0) + 0.3 * rng.normal(size=n)
    return a, b


def _per_sample(run: Callable[[int, int], None], warm: int, count: int, repeats: int = 3) -> float:
    """Best microseconds per sample of ``run(start, stop)`` over ``repeats`` timed runs."""
    run(0, warm)
    best = np.inf
    for r in range(repeats):
        start = warm + r * count
        began = time.perf_counter()
        run(start, start + count)
        best = min(best, (time.perf_counter() - began) / count)
    return best * 1e6


def _pomsrl_online(
    samples: list[dict], windows: tuple[int, ...], rounds: int, count: int
) -> dict[tuple[str, int], float]:
    """Best us/sample of OnlineMonitor.update for every (spec, T), timed in interleaved rounds.

    Round-robin over specs and windows so that load from other processes on this shared
    machine hits every cell alike, which keeps the T = 10^4 / T = 10 ratio meaningful.
    """
    from pomsrl.monitor import OnlineMonitor

    monitors = {(kind, T): OnlineMonitor(SPECS[kind].format(T=T), 1.0) for kind in SPECS for T in windows}
    warm = 2 * max(windows) + 100
    for m in monitors.values():
        for sample in samples[:warm]:
            m.update(sample)
    best = {key: np.inf for key in monitors}
    for r in range(rounds):
        chunk = samples[warm + r * count : warm + (r + 1) * count]
        for key, m in monitors.items():
            update = m.update
            began = time.perf_counter()
            for sample in chunk:
                update(sample)
            best[key] = min(best[key], (time.perf_counter() - began) / count * 1e6)
    return best


def _pomsrl_offline(spec: str, a: np.ndarray, b: np.ndarray, repeats: int) -> float:
    from pomsrl.monitor import evaluate

    trace = {"a": a, "b": b}
    evaluate(spec, trace, 1.0)
    best = np.inf
    for _ in range(repeats):
        began = time.perf_counter()
        evaluate(spec, trace, 1.0)
        best = min(best, time.perf_counter() - began)
    return best / len(a) * 1e6


def _pomsrl_batch(spec: str, T: int, count: int) -> float:
    from pomsrl.monitor import BatchMonitor

    batch = BatchMonitor(spec, 1.0, BATCH)
    steps = 2 * T + 3 * count // 2
    rng = np.random.default_rng(1)
    values = rng.normal(size=(steps, BATCH, 2))
    update = batch.update_array

    def run(start: int, stop: int) -> None:
        for k in range(start, stop):
            update(values[k % steps])

    return _per_sample(run, warm=2 * T + 100, count=count) / BATCH


def _pomsrl_start_ms(spec: str, repeats: int) -> float:
    """Best milliseconds to build an OnlineMonitor and let it go (freed at once: no reference cycle)."""
    from pomsrl.monitor import OnlineMonitor

    best = np.inf
    for _ in range(repeats):
        began = time.perf_counter()
        OnlineMonitor(spec, 1.0)
        best = min(best, time.perf_counter() - began)
    return best * 1e3


def _budgeted(step: Callable[[int], None], estimate_us: float, budget_s: float) -> float | None:
    """Time ``step(k)`` for up to ``budget_s``; None when the estimate says it would not fit."""
    if estimate_us * 3 > budget_s * 1e6:
        return None
    step(0)
    count, began = 0, time.perf_counter()
    while time.perf_counter() - began < budget_s and count < 20_000:
        count += 1
        step(count)
    return (time.perf_counter() - began) / count * 1e6


def _rtamt(kind: str, T: int, a: np.ndarray, b: np.ndarray, estimate: float, budget_s: float) -> float | None:
    import rtamt

    spec = rtamt.StlDiscreteTimeSpecification()
    for name in ("a", "b", "out"):
        spec.declare_var(name, "float")
    spec.spec = RTAMT[kind].format(T=T)
    spec.parse()
    n = len(a)
    return _budgeted(lambda k: spec.update(k, [("a", float(a[k % n])), ("b", float(b[k % n]))]), estimate, budget_s)


def _reelay(kind: str, T: int, samples: list[dict], count: int) -> float:
    import reelay

    m = reelay.discrete_timed_monitor(pattern=REELAY[kind].format(T=T), semantics="robustness", condense=False)
    update = m.update

    def run(start: int, stop: int) -> None:
        for sample in samples[start:stop]:
            update(sample)

    return _per_sample(run, warm=2 * T + 100, count=count, repeats=2)


def _derived_rows(rounds: int, count: int) -> list[dict]:
    """Cost of the case study's default spec (dt = 0.1 s) with its safe distances computed three ways."""
    from pomsrl.carfollowing import DEFAULT_SPEC
    from pomsrl.carfollowing.defaults import scenario_file
    from pomsrl.carfollowing.safety import SafeDistanceParams, safe_distance_signals
    from pomsrl.cosim.scenario import load_scenario
    from pomsrl.monitor import OnlineMonitor, expression_signal

    rng = np.random.default_rng(2)
    n = count
    columns = {
        "v": rng.uniform(5, 30, n),
        "v_f": rng.uniform(5, 30, n),
        "v_b": rng.uniform(5, 30, n),
        "d_f": rng.uniform(5, 80, n),
        "d_b": rng.uniform(5, 80, n),
        "lat_offset": rng.uniform(-0.5, 0.5, n),
    }
    columns["d_f_safe"] = columns["v"] + columns["v"] ** 2 / 16
    columns["d_b_safe"] = columns["v_b"] + columns["v_b"] ** 2 / 16
    samples = [{k: float(v[i]) for k, v in columns.items()} for i in range(n)]
    params = SafeDistanceParams.from_scenario(load_scenario(scenario_file("car_following")))
    variants = {
        "precomputed d_*_safe in the sample": OnlineMonitor(DEFAULT_SPEC, 0.1),
        "ExpressionSignal (inlined in the kernel)": OnlineMonitor(
            DEFAULT_SPEC,
            0.1,
            derived=[
                expression_signal("d_f_safe = 1.0*v + v^2/16"),
                expression_signal("d_b_safe = 1.0*v_b + v_b^2/16"),
            ],
        ),
        "carfollowing.safety compiled C (DerivedSignal)": OnlineMonitor(
            DEFAULT_SPEC,
            0.1,
            derived=safe_distance_signals(params),
        ),
    }
    best = {name: np.inf for name in variants}
    for _ in range(rounds):
        for name, m in variants.items():
            update = m.update
            began = time.perf_counter()
            for sample in samples:
                update(sample)
            best[name] = min(best[name], (time.perf_counter() - began) / n * 1e6)
    return [{"safe distances": name, "pomsrl_online_us": us} for name, us in best.items()]


def main(quick: bool = False) -> None:
    logging.getLogger().setLevel(logging.ERROR)  # rtamt logs a warning per implicit variable
    windows, budget_s = WINDOWS(quick), BUDGET_S(quick)
    n = 2 * max(windows) + TRACE(quick)
    a, b = _signals(n)
    samples = [{"a": float(x), "b": float(y)} for x, y in zip(a, b)]
    rows = []
    online_us = _pomsrl_online(samples, windows, *ONLINE(quick))
    for kind in SPECS:
        previous: tuple[int, float | None] = (windows[0], 0.0)  # the last window's (T, rtamt us): time the first
        for T in windows:
            spec = SPECS[kind].format(T=T)
            online = online_us[kind, T]
            last_T, last_us = previous
            estimate = np.inf if last_us is None else last_us * (T / last_T) ** RTAMT_GROWTH[kind]
            rtamt_us = _rtamt(kind, T, a, b, estimate, budget_s)
            previous = (T, rtamt_us)
            rows.append(
                {
                    "spec": kind,
                    "T": T,
                    "pomsrl_online_us": online,
                    "vs_T10": online / online_us[kind, windows[0]],
                    "pomsrl_offline_us": _pomsrl_offline(spec, a, b, OFFLINE_REPEATS(quick)),
                    f"pomsrl_batch{BATCH}_us": _pomsrl_batch(spec, T, BATCH_STEPS(quick)),
                    "pomsrl_start_ms": _pomsrl_start_ms(spec, START_REPEATS(quick)),
                    "rtamt_us": "-" if rtamt_us is None else rtamt_us,
                    "reelay_us": _reelay(kind, T, samples, REELAY_SAMPLES(quick)),
                }
            )
            logging.getLogger(__name__).info("done %s T=%d", kind, T)
    write_report(
        "monitor_online",
        rows,
        quick=quick,
        budget_s=budget_s,
        batch=BATCH,
        note="microseconds per sample (batch: per monitor-sample), start in ms; dt = 1, T in samples",
    )
    write_report(
        "monitor_derived",
        _derived_rows(*DERIVED(quick)),
        quick=quick,
        note="the case study's default spec, dt = 0.1 s, microseconds per OnlineMonitor.update",
    )


if __name__ == "__main__":
    main(**vars(argument_parser(__doc__).parse_args()))
