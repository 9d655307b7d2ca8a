"""Cost of the FMU watchdog per co-simulation step (issue 12).

The supervised ``pomsrl simulate``/``train`` and ``pomsrl cosim serve`` have the master write
which instance it is calling into shared memory (:mod:`pomsrl.cosim.watch`); simulate also
records into a memory-mapped file. This measures ``CoSimulation.step`` on the default scenario
without and with the progress block, and ``Recorder.append`` in memory and memory-mapped,
interleaved in rounds so that load on the machine hits both alike. Per step: the median over
the rounds, in microseconds.

    python -m benchmarks.watchdog [--quick]
"""

from __future__ import annotations

import ctypes
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from benchmarks.report import Size, argument_parser, write_report
from pomsrl.carfollowing.defaults import scenario_file
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.recording import Recorder
from pomsrl.cosim.scenario import load_scenario

STEPS = 290
ROUNDS = Size(full=40, quick=10)
BASELINES = {"plain": "plain", "watched": "plain", "recorded": "recorded", "recorded_mmap": "recorded"}
"""What each case is compared with: the watchdog with the plain step, mmap with in-memory recording."""


def _episode(sim: CoSimulation, recorder: Recorder | None) -> float:
    sim.reset(1)
    action = [0.0, 0.0]
    started = time.perf_counter()
    for _ in range(STEPS):
        signals = sim.step(action)
        if recorder is not None:
            recorder.append(sim.time, action, signals)
    return (time.perf_counter() - started) / STEPS * 1e6


def main(quick: bool = False) -> None:
    scenario = load_scenario(scenario_file("car_following"))
    results: dict[str, list[float]] = {name: [] for name in BASELINES}
    folder = Path(tempfile.mkdtemp(prefix="pomsrl-bench-watchdog-"))
    rounds = ROUNDS(quick)
    with CoSimulation(scenario) as sim:
        progress = (ctypes.c_int64 * 8)()
        for _ in range(rounds):
            sim.progress = None
            results["plain"].append(_episode(sim, None))
            sim.progress = progress
            results["watched"].append(_episode(sim, None))
            results["recorded"].append(_episode(sim, Recorder(sim.action_names, sim.signal_names, STEPS + 1)))
            spill = Recorder(sim.action_names, sim.signal_names, STEPS + 1, folder / "spill.npy")
            results["recorded_mmap"].append(_episode(sim, spill))
            spill.discard_spill()
    shutil.rmtree(folder, ignore_errors=True)
    median = {name: statistics.median(values) for name, values in results.items()}
    rows = [
        {
            "case": name,
            "us_per_step": median[name],
            "baseline": baseline,
            "overhead_us": median[name] - median[baseline],
            "vs_baseline": median[name] / median[baseline],
        }
        for name, baseline in BASELINES.items()
    ]
    write_report("watchdog", rows, quick=quick, steps=STEPS, rounds=rounds, per_round_us=results)


if __name__ == "__main__":
    main(**vars(argument_parser(__doc__).parse_args()))
