"""``pomsrl spec check``, ``eval`` and ``export-fmu``: the pSTL monitor (:mod:`pomsrl.monitor`) on the command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from pomsrl.app.numbers import positive_float
from pomsrl.app.streams import Report

if TYPE_CHECKING:
    from pomsrl.carfollowing.defaults import Spec
    from pomsrl.cosim.scenario import Scenario
    from pomsrl.monitor import Formula


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``spec check``, ``spec eval`` and ``spec export-fmu`` to the top-level parser."""
    from pomsrl.carfollowing.defaults import SPECS

    spec_help = f"a pSTL formula, or a named spec: {', '.join(SPECS)} (with the safe distances it reads)"
    spec = subparsers.add_parser("spec", help="check pSTL specs and evaluate them on traces")
    actions = spec.add_subparsers(dest="spec_command", metavar="ACTION", required=True)

    check = actions.add_parser("check", help="parse a spec: AST, horizon, signals (or the error)")
    check.add_argument("formula", help=spec_help + ", e.g. 'historically[0, 2](d_f > 5)'")
    check.add_argument(
        "--dt", type=float, default=None, help="step in seconds: also check bounds and print the horizon in steps"
    )
    check.add_argument("--signals", default=None, help="comma-separated names the spec may use")
    _derived_argument(check)
    check.set_defaults(handler=_check)

    evaluate = actions.add_parser("eval", help="offline robustness of a recorded trace")
    evaluate.add_argument("formula", help=spec_help)
    evaluate.add_argument("trace", type=Path, help="trajectory.csv (header row) or .npz")
    evaluate.add_argument(
        "--dt", type=float, default=None, help="step in seconds (default: from the trace's time column)"
    )
    evaluate.add_argument("--plot", type=Path, default=None, help="write a PNG like Fig. 7")
    evaluate.add_argument("--out", type=Path, default=None, help="write time, robustness, satisfied per sample as CSV")
    evaluate.add_argument(
        "--clauses",
        action="store_true",
        help="per top-level clause (the operands of the 'and' under any outer historically), on how many samples "
        "it determines rho (its minimum; ties split)",
    )
    evaluate.add_argument(
        "--clauses-out",
        type=Path,
        default=None,
        metavar="FILE.json",
        help="write that table as JSON (implies --clauses)",
    )
    evaluate.add_argument(
        "--lead-time",
        type=positive_float,
        default=2.0,
        metavar="SECONDS",
        help="with --clauses: the window before each violation in which rho should come from the clause then "
        "violated (default 2)",
    )
    _derived_argument(evaluate)
    evaluate.set_defaults(handler=_eval)

    export = actions.add_parser(
        "export-fmu", help="write the monitor as an FMU (FMI 2.0 and 3.0 Co-Simulation) for any FMI tool"
    )
    export.add_argument("formula", help=spec_help)
    export.add_argument("--dt", type=float, required=True, help="sampling step in seconds (the communication step)")
    export.add_argument(
        "--out", type=Path, required=True, help="FMI 2.0 file, e.g. Monitor.fmu (FMI 3.0: fmi3/Monitor.fmu beside it)"
    )
    export.add_argument(
        "--derived",
        action="append",
        default=[],
        metavar="'NAME = EXPR' | NAME",
        help="a derived signal: an expression (inlined), or d_f_safe / d_b_safe, the case study's CasADi safe "
        "distances as generated C with their limits as FMU parameters (repeatable)",
    )
    export.add_argument(
        "--safe-distances",
        "--safe-distance",  # monitor serve's former spelling, kept as an alias
        dest="safe_distances",
        choices=("derived", "paper"),
        default=None,
        help="add both safe distances in this variant (default for a named spec or a bare --derived name: derived)",
    )
    export.add_argument(
        "--scenario", default="car_following", help="scenario stating the safe distances' limits (start values)"
    )
    export.add_argument(
        "--unit", action="append", default=[], metavar="SIGNAL=UNIT", help="unit of an input, e.g. d_f=m (repeatable)"
    )
    export.add_argument(
        "--outputs", choices=("rho", "all"), default="rho", help="rho and sat, or also rho_<k> per subformula"
    )
    export.add_argument("--fmi", choices=("2", "3", "both"), default="both", help="FMI versions to write")
    export.add_argument("--name", default=None, help="modelIdentifier (default: the stem of --out)")
    export.add_argument(
        "--max-multiple", type=int, default=1, help="also accept doStep with h = k*dt for k up to this (inputs held)"
    )
    export.add_argument("--stop-time", type=float, default=10.0, help="DefaultExperiment stopTime (s)")
    export.add_argument("--force", action="store_true", help="rebuild even if the FMU is up to date")
    export.set_defaults(handler=_export_fmu)


def _derived_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--derived",
        action="append",
        default=[],
        metavar="'NAME = EXPR'",
        help="a derived signal, e.g. 'd_f_safe = 1.0*v + v^2/16' (repeatable)",
    )
    parser.add_argument(
        "--safe-distances",
        "--safe-distance",  # monitor serve's former spelling, kept as an alias
        dest="safe_distances",
        choices=("derived", "paper", "none"),
        default=None,
        help="add the car-following d_f_safe and d_b_safe in this variant, with the limits of --scenario "
        "(default: derived for a named spec, none for a formula)",
    )
    parser.add_argument(
        "--scenario",
        default=None,
        help="scenario stating the safe distances' limits (default: for a trace in a run folder of pomsrl "
        "simulate, that run's scenario and start values; else car_following)",
    )


def _derived_signals(args: argparse.Namespace, spec: Spec, trace: Path | None = None) -> tuple[list, str | None]:
    """The --derived expressions plus the CasADi safe distances the spec or the options ask for.

    Also returns the line that names the safe distances' limits (None without them): the same
    trace can be satisfied under one scenario's braking limits and violated under another's,
    so a result is only readable next to them.
    """
    from dataclasses import fields

    from pomsrl import monitor

    derived: list = [monitor.expression_signal(text) for text in args.derived]
    variant = spec.safe_distance_variant(args.safe_distances)
    if variant is None:
        return derived, None
    from pomsrl.carfollowing.safety import SafeDistanceParams, safe_distance_signals

    scenario, origin = _limits_scenario(args.scenario, trace)
    params = SafeDistanceParams.from_scenario(scenario)
    derived += safe_distance_signals(params, variant=variant)
    values = ", ".join(f"{f.name} = {getattr(params, f.name):.10g}" for f in fields(params))
    return derived, f"{variant} safe distances, limits of {origin}: {values}"


def _limits_scenario(name_or_path: str | None, trace: Path | None) -> tuple[Scenario, str]:
    """The scenario whose start values give the safe distances' limits, and where it came from.

    ``--scenario`` wins. Else a trace in a run folder of ``pomsrl simulate`` takes that run's
    scenario and start values (its config.toml keeps both), the limits it was driven under,
    rather than the default scenario's. Else the shipped default.
    """
    from pomsrl.carfollowing.defaults import scenario_file
    from pomsrl.cosim.scenario import load_scenario
    from pomsrl.cosim.simulate import load_run_scenario

    if name_or_path is None and trace is not None:
        run = load_run_scenario(trace.parent)
        if run is not None:
            return run, f"the run in {trace.parent} (config.toml: scenario {run.path or run.name})"
    path = scenario_file(name_or_path or "car_following")
    return load_scenario(path), f"{'--scenario' if name_or_path else 'the default scenario'} {path}"


def _check(args: argparse.Namespace) -> int:
    from pomsrl import monitor
    from pomsrl.carfollowing.defaults import resolve_spec
    from pomsrl.monitor.printer import tree

    spec = resolve_spec(args.formula)
    derived, limits = _derived_signals(args, spec)
    known = None
    if args.signals is not None:
        known = [n.strip() for n in args.signals.split(",") if n.strip()]
        known += [d.name for d in derived]
    formula = monitor.parse(spec.text, signals=known, dt=args.dt)
    print(f"formula:  {formula}")
    print("ast:")
    print(tree(formula.root, indent="  "))
    print(f"horizon:  {_horizon_text(formula, args.dt)}")
    print(f"signals:  {', '.join(sorted(formula.signals))}")
    for d in derived:
        what = d.text.partition("=")[2].strip() if hasattr(d, "text") else d.description
        print(f"derived:  {d.name}: {what} (reads {', '.join(d.inputs)})")
    if limits is not None:
        print(f"limits:   {limits}")
    return 0


def _horizon_text(formula: Formula, dt: float | None) -> str:
    """Horizon in seconds, and in steps / history samples when dt is known."""
    import math

    from pomsrl.monitor import syntax

    if dt is None and any(isinstance(n, syntax.Prev) for n in syntax.walk(formula.root)):
        return "pass --dt (prev looks back one step)"
    seconds = formula.horizon(dt)
    if dt is None or math.isinf(seconds):
        return f"{seconds:g} s" + (" (unbounded: not usable for the h-MDP)" if math.isinf(seconds) else "")
    steps = formula.horizon_steps(dt)
    return f"{seconds:g} s = {steps} steps (h-MDP history of {steps + 1} samples)"


def _eval(args: argparse.Namespace) -> int:
    import numpy as np

    from pomsrl import monitor
    from pomsrl.carfollowing.defaults import resolve_spec
    from pomsrl.monitor.formula import check_dt
    from pomsrl.monitor.plots import check_plot_path
    from pomsrl.monitor.traces import check_time_column, infer_dt, load_trace, time_column, write_robustness

    say = Report(sys.stdout)  # a reader that leaves early (| head) must not cost the files
    if args.plot is not None:
        check_plot_path(args.plot)  # a format matplotlib cannot write is refused before any work
    spec = resolve_spec(args.formula)
    trace = load_trace(args.trace)
    dt = check_dt(args.dt) if args.dt is not None else infer_dt(trace)
    stamps = time_column(trace)
    if args.dt is not None and stamps is not None:
        check_time_column(stamps, dt)  # a time column that disagrees with --dt is refused
    derived, limits = _derived_signals(args, spec, args.trace)
    known = [*trace, *(d.name for d in derived)]
    formula = monitor.parse(spec.text, signals=known, dt=dt)
    clauses = args.clauses or args.clauses_out is not None
    if clauses:
        from pomsrl.monitor.clauses import top_level_clauses

        top_level_clauses(formula)  # a spec without top-level clauses is refused before any output
    rho = monitor.evaluate(formula, trace, dt, derived=derived)
    times = time_column(trace)
    times = np.arange(len(rho)) * dt if times is None else times
    satisfied = rho >= 0
    say(f"formula:    {formula}")
    say(f"samples:    {len(rho)} (dt = {dt:g} s)")
    if limits is not None:
        say(f"limits:     {limits}")
    if len(rho):
        say(f"robustness: min {rho.min():.6g} at t = {times[int(np.argmin(rho))]:g} s, final {rho[-1]:.6g}")
        say(f"satisfied:  {satisfied.mean() * 100:.1f} % of samples")
        violated = np.flatnonzero(~satisfied)
        say("first violation: " + (f"t = {times[violated[0]]:g} s" if len(violated) else "none"))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        say(f"wrote {write_robustness(args.out, times, rho, satisfied)}")
    if args.plot is not None:
        from pomsrl.monitor.plots import plot_robustness

        say(f"wrote {plot_robustness(times, rho, str(formula), args.plot)}")
    if clauses:
        _print_clauses(args, formula, trace, dt, derived, limits, say)
    return say.status(0)


def _print_clauses(
    args: argparse.Namespace, formula: Formula, trace: dict, dt: float, derived: list, limits: str | None, say: Report
) -> None:
    """The table of ``--clauses``: per top-level clause, the share of samples it determines rho on."""
    import json

    from pomsrl import monitor
    from pomsrl.monitor.clauses import TIE_RULE

    result = monitor.clause_attribution(formula, trace, dt, derived=derived)
    say(f"clauses:    which top-level clause determines rho (is its minimum), over {result.samples} samples")
    say(f"  {'share':>7}  {'attains':>7}  {'alone':>7}  clause")
    rows = zip(result.clauses, result.share, result.attains, result.alone, strict=True)
    for clause, *fractions in rows:
        say("  " + "  ".join(f"{100 * f:5.1f} %" for f in fractions) + f"  {clause}")
    say(f"  ties on {100 * result.tied:.1f} % of samples ({TIE_RULE})")
    warnings = monitor.violation_warnings(formula, trace, dt, derived=derived, lead_time=args.lead_time)
    say(f"  before violations: {warnings.describe()}")
    if args.clauses_out is not None:
        record = {
            "trace": str(args.trace),
            "dt": dt,
            "limits": limits,
            **result.to_dict(),
            "before_violations": warnings.to_dict(),
        }
        args.clauses_out.parent.mkdir(parents=True, exist_ok=True)
        args.clauses_out.write_text(json.dumps(record, indent=2) + "\n")
        say(f"wrote {args.clauses_out}")


def _units(pairs: list[str]) -> dict[str, str]:
    from pomsrl.monitor.errors import ExportError

    units = {}
    for pair in pairs:
        name, equals, unit = pair.partition("=")
        if not equals or not name.strip() or not unit.strip():
            raise ExportError(f"--unit {pair!r}: write SIGNAL=UNIT, e.g. --unit d_f=m")
        units[name.strip()] = unit.strip()
    return units


def _export_fmu(args: argparse.Namespace) -> int:
    import math

    from pomsrl.app.monitor_fmu import ExportConfig, export_monitor_fmu
    from pomsrl.carfollowing.defaults import resolve_spec

    spec = resolve_spec(args.formula)
    versions = (2, 3) if args.fmi == "both" else (int(args.fmi),)
    result = export_monitor_fmu(
        ExportConfig(
            formula=spec.text,
            dt=args.dt,
            out=args.out,
            name=args.name,
            derived=args.derived,
            safe_distances=spec.safe_distance_variant(args.safe_distances),
            scenario=args.scenario,
            units=_units(args.unit),
            outputs=args.outputs,
            fmi_versions=versions,
            max_multiple=args.max_multiple,
            stop_time=args.stop_time,
            force=args.force,
        )
    )
    model = result.model
    horizon = "unbounded" if math.isinf(model.horizon) else f"{model.horizon:g} s = {model.horizon_steps} steps"
    print(f"formula:    {model.canonical}")
    print(f"horizon:    {horizon}")
    print("inputs:     " + (", ".join(f"{n} [{u}]" if u else n for n, u in model.inputs) or "none"))
    print("parameters: " + ", ".join(["inputs_at_step_end", *(f"{p.name} = {p.start:g}" for p in model.parameters)]))
    print(f"outputs:    {', '.join(name for name, _ in model.outputs)}")
    for build in result.builds:
        print(f"{build.status:>10}  FMI {build.fmi_version}.0  {build.path}")
    return 0
