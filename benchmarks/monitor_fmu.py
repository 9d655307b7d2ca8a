"""Per-step cost of the exported monitor FMU, beside the online monitor, in one run (issue 14).

Run: ``python -m benchmarks.monitor_fmu [--quick]``. For each spec the same lowered program runs
- through the FMU from C (``benchmarks/c/monitor_fmu_loop.c`` calling the FMU's
  ``fmi2SetReal`` + ``fmi2DoStep`` + ``fmi2GetReal``, and ``fmi2DoStep`` alone);
- in the monitor's kernel from C (``pstl_step`` in the same binary, no FMI layer);
- as pomsrl's online monitor from Python (``OnlineMonitor.update(dict)``, what a pomsrl
  user calls per sample).
The goal (issue 14) is a doStep within 2x of the online monitor's per-sample cost. With the
CasADi safe distances the FMU evaluates them in C inside doStep, the online monitor through
two compiled calls from Python, and the C kernel row reads them precomputed.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.report import Size, argument_parser, write_report

C_SOURCE = Path(__file__).resolve().parent / "c" / "monitor_fmu_loop.c"
DT = 0.1
STEPS = Size(full=200_000, quick=20_000)
"""FMU and kernel steps per timed run (in C)."""
ONLINE = Size(full=(30_000, 5), quick=(3_000, 2))
"""OnlineMonitor samples per timed run, and runs (best of)."""
PAPER = "historically[0, 2]((d_f > d_f_safe) and once[0, 2](d_b > d_b_safe))"
CASES = {
    "formula 16, d_*_safe as inputs": (PAPER, ()),
    "formula 16, CasADi d_*_safe in C": (PAPER, ("d_f_safe", "d_b_safe")),
    "since, T = 1000 steps": ("historically[0, 100]((a > 0) since[0, 100] (b > 0))", ()),
}


def _program_file(formula: str, derived: tuple[str, ...], fmu: Path, folder: Path, path: Path) -> Path:
    """The lowered program and the FMU's value references, in the harness's text format."""
    from fmpy import read_model_description

    from pomsrl.monitor.derived import DerivedSignal
    from pomsrl.monitor.program import lower
    from pomsrl.monitor.resolve import resolve

    placeholders = [DerivedSignal(name, (), float) for name in derived]
    resolved = resolve(formula, placeholders)
    program = lower(resolved.formula, DT)
    md = read_model_description(str(fmu))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    numbers = [program.code.shape[0], program.n_pre, program.n_slots, max(1, len(program.inputs))]
    numbers += [len(program.dstate_init), len(program.istate_init), program.root]
    lines = [" ".join(map(str, numbers)), " ".join(map(str, program.code.ravel().tolist()))]
    lines.append(f"{len(program.consts)} " + " ".join(repr(float(v)) for v in program.consts))
    lines.append(" ".join(_c_double(float(v)) for v in program.dstate_init))
    lines.append(" ".join(map(str, program.istate_init.tolist())))
    lines.append(f"{len(inputs)} " + " ".join(str(vrs[n]) for n in inputs) + f" {vrs['rho']}")
    path.write_text("\n".join(lines) + "\n")
    return path


def _c_double(value: float) -> str:
    return "inf" if value == np.inf else "-inf" if value == -np.inf else repr(value)


def time_fmu_and_kernel(
    formula: str, derived: tuple[str, ...], tmp: Path, binary: Path, steps: int
) -> tuple[float, float, float]:
    """ns per step: FMU set+doStep+get, FMU doStep, kernel pstl_step (best of 5 runs each)."""
    from fmpy import extract, read_model_description

    from pomsrl.app.monitor_fmu import ExportConfig, export_monitor_fmu

    out = tmp / f"M{abs(hash((formula, derived)))}" / "Monitor.fmu"
    fmu = export_monitor_fmu(ExportConfig(formula, DT, out, derived=derived, fmi_versions=(2,))).builds[0].path
    md = read_model_description(str(fmu))
    unzip = Path(extract(str(fmu), str(out.parent / "unzipped")))
    program = _program_file(formula, derived, fmu, out.parent, out.parent / "program.txt")
    so = unzip / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    result = subprocess.run(
        [str(binary), str(steps), str(DT), str(so), md.guid, str(program)], capture_output=True, text=True, check=True
    )
    full, step, kernel = (float(v) for v in result.stdout.split())
    return full, step, kernel


def time_online(formula: str, derived: tuple[str, ...], samples: int, repeats: int) -> float:
    """µs per sample of OnlineMonitor.update(dict) on slowly varying signals (best of ``repeats``)."""
    from pomsrl.carfollowing.defaults import scenario_file
    from pomsrl.carfollowing.safety import SafeDistanceParams, safe_distance_signals
    from pomsrl.cosim.scenario import load_scenario
    from pomsrl.monitor import OnlineMonitor

    signals = []
    if derived:
        params = SafeDistanceParams.from_scenario(load_scenario(scenario_file("car_following")))
        signals = [s for s in safe_distance_signals(params) if s.name in derived]
    monitor = OnlineMonitor(formula, DT, derived=signals)
    names = monitor.signals
    rows = [{n: 10.0 * np.sin(k / (40.0 + 7.0 * j)) + j for j, n in enumerate(names)} for k in range(samples)]
    for row in rows:
        monitor.update(row)
    best = np.inf
    for _ in range(repeats):
        began = time.perf_counter()
        for row in rows:
            monitor.update(row)
        best = min(best, (time.perf_counter() - began) / samples)
    return best * 1e6


def main(quick: bool = False) -> None:
    import fmpy

    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        raise RuntimeError("benchmarks.monitor_fmu needs a C compiler (cc or gcc)")
    steps, (samples, repeats) = STEPS(quick), ONLINE(quick)
    rows = []
    with tempfile.TemporaryDirectory(prefix="pomsrl-bench-monitor-fmu-") as folder:
        tmp = Path(folder)
        binary = tmp / "monitor_fmu_loop"
        headers = Path(fmpy.__file__).parent / "c-code"
        monitor_dir = Path(__file__).resolve().parent.parent / "monitor"
        command = [compiler, "-O2", "-std=c99", "-D_POSIX_C_SOURCE=200809L", "-ffp-contract=off"]
        command += [f"-I{headers}", f"-I{monitor_dir}", str(C_SOURCE), "-o", str(binary), "-ldl", "-lm"]
        subprocess.run(command, check=True)
        for case, (formula, derived) in CASES.items():
            full, step, kernel = time_fmu_and_kernel(formula, derived, tmp, binary, steps)
            online = time_online(formula, derived, samples, repeats)
            rows.append(
                {
                    "spec": case,
                    "fmu_set_step_get_us": full / 1000,
                    "fmu_doStep_us": step / 1000,
                    "kernel_c_us": kernel / 1000,
                    "online_update_us": online,
                    "fmu_vs_online": full / 1000 / online,
                    "fmu_vs_kernel_c": full / kernel,
                }
            )
    write_report(
        "monitor_fmu",
        rows,
        quick=quick,
        dt=DT,
        fmu_steps=steps,
        online_samples=samples,
        goals={"fmu_vs_online": 2.0},
        note=f"FMU and kernel timed from C in one binary (best of 5); online from Python (best of {repeats})",
    )


if __name__ == "__main__":
    main(**vars(argument_parser(__doc__).parse_args()))
