"""Cost of the FMU watchdog per co-simulation step (issue 12).

The supervised ``pomsrl simulate``/``train`` and ``pomsrl cosim serve`` have the master write
which instance it is calling into shared memory (:mod:`pomsrl.cosim.watch`); simulate also
records into a memory-mapped file. This measures ``CoSimulation.step`` on the default scenario
without and with the progress block, and ``Recorder.append`` in memory and memory-mapped,
interleaved in rounds so that load on the machine hits both alike.

    python -m benchmarks.watchdog
"""

from __future__ import annotations

import ctypes
import json
import statistics
import tempfile
import time
from pathlib import Path

from pomsrl.carfollowing.defaults import scenario_file
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.recording import Recorder
from pomsrl.cosim.scenario import load_scenario

STEPS = 290
ROUNDS = 40


def _episode(sim: CoSimulation, recorder: Recorder | None) -> float:
    sim.reset(1)
    action = [0.0, 0.0]
    started = time.perf_counter()
    for _ in range(STEPS):
        signals = sim.step(action)
        if recorder is not None:
            recorder.append(sim.time, action, signals)
    return (time.perf_counter() - started) / STEPS * 1e6


def main() -> dict:
    scenario = load_scenario(scenario_file("car_following"))
    results: dict[str, list[float]] = {"plain": [], "watched": [], "recorded": [], "recorded_mmap": []}
    folder = Path(tempfile.mkdtemp())
    with CoSimulation(scenario) as sim:
        progress = (ctypes.c_int64 * 8)()
        for _ in range(ROUNDS):
            sim.progress = None
            results["plain"].append(_episode(sim, None))
            sim.progress = progress
            results["watched"].append(_episode(sim, None))
            results["recorded"].append(_episode(sim, Recorder(sim.action_names, sim.signal_names, STEPS + 1)))
            spill = Recorder(sim.action_names, sim.signal_names, STEPS + 1, folder / "spill.npy")
            results["recorded_mmap"].append(_episode(sim, spill))
            spill.discard_spill()
    summary = {name: statistics.median(values) for name, values in results.items()}
    summary["watch_overhead_us"] = summary["watched"] - summary["plain"]
    summary["mmap_recording_overhead_us"] = summary["recorded_mmap"] - summary["recorded"]
    print(json.dumps({k: round(v, 3) for k, v in summary.items()}, indent=2))
    return summary


if __name__ == "__main__":
    main()
