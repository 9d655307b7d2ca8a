"""Per-step cost of the co-simulation master on the default scenario, side by side with
a bare fmpy loop over the same FMUs and with the same FMUs stepped from C; plus reset cost.

Run: ``python -m benchmarks.cosim_step [--quick]`` (after ``pomsrl fmus build``).

- *master*: :class:`cosim.master.CoSimulation.step` (connections, adapters, signals,
  termination checks included).
- *bare fmpy*: ``FMU2Slave.setReal`` + ``doStep`` + ``getReal`` per FMU, with the same
  input and output variables, as a user would write it with fmpy's convenience API.
- *raw C*: ``benchmarks/c/fmu_loop.c`` calling the same three functions of the same ``.so``.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from benchmarks.report import Size, argument_parser, write_report
from pomsrl.carfollowing.defaults import scenario_file
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import Scenario, load_scenario, referenced_variables

SCENARIO = "car_following"
"""The shipped scenario, by name (package data of pomsrl.carfollowing)."""
C_SOURCE = Path(__file__).resolve().parent / "c" / "fmu_loop.c"
STEPS = Size(full=20_000, quick=1_000)
RESETS = Size(full=2_000, quick=100)


def _io(scenario: Scenario) -> dict[str, tuple[list[str], list[str]]]:
    """Input and output variable names per instance, as the master binds them."""
    read = referenced_variables(scenario)
    inputs: dict[str, list[str]] = {name: [] for name in scenario.instances}
    for connection in scenario.connections:
        inputs[connection.target.instance].append(connection.target.variable)
    for action in scenario.actions.values():
        for target in action.targets:
            inputs[target.target.instance].append(target.target.variable)
    return {name: (inputs[name], read[name]) for name in scenario.instances}


def time_master(scenario: Scenario, steps_total: int, resets: int) -> tuple[float, float, float]:
    """Wall and CPU microseconds per step (resets excluded), and wall microseconds per reset."""
    with CoSimulation(scenario) as sim:
        action = [0.0] * len(sim.action_names)
        wall = cpu = 0.0
        steps = 0
        while steps < steps_total:
            sim.reset(seed=steps)
            count = min(scenario.steps, steps_total - steps)
            wall_start, cpu_start = time.perf_counter(), time.process_time()
            for _ in range(count):
                sim.step(action)
            wall += time.perf_counter() - wall_start
            cpu += time.process_time() - cpu_start
            steps += count
        reset_start = time.perf_counter()
        for seed in range(resets):
            sim.reset(seed=seed)
        reset_us = (time.perf_counter() - reset_start) / resets * 1e6
    return wall / steps_total * 1e6, cpu / steps_total * 1e6, reset_us


def time_bare_fmpy(scenario: Scenario, steps: int) -> float:
    """Microseconds per step of the naive fmpy loop over the same FMUs."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    io = _io(scenario)
    slaves = []
    for name, instance in scenario.instances.items():
        md = read_model_description(str(instance.fmu))
        slave = FMU2Slave(
            guid=md.guid,
            unzipDirectory=extract(str(instance.fmu)),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        variables = {v.name: v.valueReference for v in md.modelVariables}
        inputs, outputs = io[name]
        slaves.append((slave, [variables[n] for n in inputs], [0.0] * len(inputs), [variables[n] for n in outputs]))
    dt = scenario.dt
    start = time.perf_counter()
    for k in range(steps):
        for slave, in_vrs, in_values, out_vrs in slaves:
            if in_vrs:
                slave.setReal(in_vrs, in_values)
            slave.doStep(k * dt, dt)
            slave.getReal(out_vrs)
    elapsed = (time.perf_counter() - start) / steps * 1e6
    for slave, *_ in slaves:
        slave.terminate()
        slave.freeInstance()
    return elapsed


def time_raw_c(scenario: Scenario, steps: int) -> float | None:
    """Microseconds per step with the same FMUs stepped from C (None without a C compiler)."""
    import fmpy
    from fmpy import read_model_description

    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        return None
    io = _io(scenario)
    with tempfile.TemporaryDirectory() as tmp:
        binary = Path(tmp) / "fmu_loop"
        headers = Path(fmpy.__file__).parent / "c-code"
        subprocess.run([compiler, "-O2", f"-I{headers}", str(C_SOURCE), "-o", str(binary), "-ldl"], check=True)
        args, stdin = [str(binary), str(steps * 10), str(scenario.dt)], []
        for name, instance in scenario.instances.items():
            md = read_model_description(str(instance.fmu))
            unzip = Path(tmp) / name
            fmpy.extract(str(instance.fmu), str(unzip))
            so = unzip / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
            variables = {v.name: v.valueReference for v in md.modelVariables}
            inputs, outputs = io[name]
            args += [str(so), md.guid, str(len(inputs)), str(len(outputs))]
            stdin += [str(variables[n]) for n in inputs + outputs]
        result = subprocess.run(args, input=" ".join(stdin), capture_output=True, text=True, check=True)
    return float(result.stdout) / 1000.0


def main(quick: bool = False) -> None:
    path = scenario_file(SCENARIO)
    scenario = load_scenario(path)
    steps, resets = STEPS(quick), RESETS(quick)
    master_wall, master_cpu, reset_us = time_master(scenario, steps, resets)
    bare = time_bare_fmpy(scenario, steps)
    raw = time_raw_c(scenario, steps)
    n = len(scenario.instances)
    rows = [
        {"loop": "pomsrl master", "us_per_step": master_wall, "cpu_us_per_step": master_cpu, "vs_master": 1.0},
        {
            "loop": "bare fmpy (setReal+doStep+getReal)",
            "us_per_step": bare,
            "cpu_us_per_step": "",
            "vs_master": bare / master_wall,
        },
        {
            "loop": "raw C, same .so",
            "us_per_step": raw if raw is not None else "n/a",
            "cpu_us_per_step": "",
            "vs_master": raw / master_wall if raw else "n/a",
        },
        {
            "loop": "master reset (fmi2Reset + start values + init)",
            "us_per_step": reset_us,
            "cpu_us_per_step": "",
            "vs_master": "",
        },
    ]
    write_report(
        "cosim_step",
        rows,
        quick=quick,
        fmus=n,
        steps=steps,
        resets=resets,
        scenario=str(path),
        goals={"master_cpu_us_per_step": 10.0, "reset_us": 50.0},
    )


if __name__ == "__main__":
    main(**vars(argument_parser(__doc__).parse_args()))
