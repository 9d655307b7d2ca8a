"""``pomsrl derive [--verify] [--out DIR]``: build the safe distances and show the evidence."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pomsrl.app.streams import Report

if TYPE_CHECKING:
    from pomsrl.carfollowing.safety.params import SafeDistanceParams

# Operating points (follower speed, leader speed) of the sensitivity table.
SENSITIVITY_POINTS = ((10.0, 10.0), (20.0, 15.0), (30.0, 30.0), (35.0, 20.0), (10.0, 25.0))


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``derive`` subcommand."""
    parser = subparsers.add_parser(
        "derive",
        help="derive the safe distances with CasADi, build the fast path, optionally verify",
        description="Derive d_f_safe and d_b_safe, compile them, print sensitivities; with "
        "--verify run every check and exit 0 only if all pass.",
    )
    parser.add_argument("--verify", action="store_true", help="run the verification report")
    parser.add_argument("--out", type=Path, default=Path("runs/derive"), help="folder for JSON and plots")
    parser.add_argument(
        "--params",
        type=Path,
        help="TOML table of SafeDistanceParams fields over the default scenario's limits, to use/verify too",
    )
    parser.add_argument("--variant", choices=("derived", "paper"), default="derived", help="formulas to build")
    parser.add_argument("--grid-step", type=float, default=0.5, help="speed grid spacing for --verify (m/s)")
    parser.add_argument("--samples", type=int, default=20000, help="random points for --verify")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")
    parser.add_argument(
        "--fmu",
        type=Path,
        help="Vehicle FMU for the cross-check on the real model (default: pomsrl's own, built if needed)",
    )
    parser.add_argument("--no-fmu", action="store_true", help="skip the Vehicle FMU cross-check")
    parser.set_defaults(handler=run_derive)


def load_params(path: Path | None) -> SafeDistanceParams:
    """The default scenario's limits, overridden by a flat TOML table if given."""
    import tomllib

    from pomsrl.carfollowing.defaults import DEFAULT_SCENARIO
    from pomsrl.carfollowing.safety.params import SafeDistanceParams
    from pomsrl.cosim.scenario import load_scenario
    from pomsrl.monitor.safety.errors import SafeDistanceError

    table = {}
    if path is not None:
        try:
            table = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as error:
            raise SafeDistanceError(f"cannot read safe-distance parameters {path}: {error}") from error
    return SafeDistanceParams.from_scenario(load_scenario(DEFAULT_SCENARIO), table)


def run_derive(args: argparse.Namespace) -> int:
    """Build (and with --verify, check) the safe distances; write results under --out."""
    from dataclasses import asdict

    from pomsrl.carfollowing.safety.signals import SIGNAL_INPUTS, jacobian_function, safe_distance_signals

    say = Report(sys.stdout)  # a reader that leaves early (| head) must not cost the files
    params = load_params(args.params)
    args.out.mkdir(parents=True, exist_ok=True)
    signals = safe_distance_signals(params, args.variant)
    rows = []
    say(f"safe distances, variant {args.variant!r}, parameters: {asdict(params)}")
    for signal in signals:
        say(f"  {signal.name}({', '.join(signal.inputs)}): {signal.description}")
        jacobian = jacobian_function(params, signal.name, args.variant)
        for follow, lead in SENSITIVITY_POINTS:
            value, gradient = jacobian(follow, lead, params.eps_v, params.eps_d)
            grad = [float(g) for g in gradient.full().ravel()]
            wrt = [*SIGNAL_INPUTS[signal.name], "eps_v", "eps_d"]
            rows.append(
                {
                    "signal": signal.name,
                    signal.inputs[0]: follow,
                    signal.inputs[1]: lead,
                    "value_m": float(value),
                    **{f"d/d{k}": g for k, g in zip(wrt, grad)},
                }
            )
            shown = "  ".join(f"d/d{k}={g:+.3f}" for k, g in zip(wrt, grad))
            say(f"    at {signal.inputs[0]}={follow:g}, {signal.inputs[1]}={lead:g}: {float(value):8.3f} m   {shown}")
    derivation = {"variant": args.variant, "params": asdict(params), "sensitivities": rows}
    (args.out / "derivation.json").write_text(json.dumps(derivation, indent=2))
    if not args.verify:
        say(f"wrote {args.out / 'derivation.json'}")
        return say.status(0)
    return say.status(_run_verify(args, params, say))


def _run_verify(args: argparse.Namespace, params: SafeDistanceParams, say: Report) -> int:
    from pomsrl.carfollowing.safety.verify import VerifyConfig, default_param_sets, verify

    sets = default_param_sets()
    if args.params is not None:
        sets["user"] = params
    fmu = args.fmu
    if fmu is None and not args.no_fmu:
        from pomsrl.fmus import build_all, fmu_path

        build_all()
        fmu = fmu_path("Vehicle")
    elif args.no_fmu:
        fmu = None
    config = VerifyConfig(param_sets=sets, grid_step=args.grid_step, samples=args.samples, fmu=fmu)
    report = verify(config)
    outcomes = report.pop("_outcomes")
    say(format_report(report))
    (args.out / "verify.json").write_text(json.dumps(report, indent=2, default=float))
    say(f"wrote {args.out / 'verify.json'}")
    if not args.no_plots:
        from pomsrl.carfollowing.safety.plots import plot_closest_approach, plot_grids

        for set_name in ("default", "disturbed"):
            say(f"wrote {plot_grids(outcomes, config.speeds(), args.out, set_name)}")
        say(f"wrote {plot_closest_approach(args.out, sets['hard_follower'], 34.0, 30.0)}")
    return 0 if report["passed"] else 1


def format_report(report: dict[str, Any]) -> str:
    """The verification report as text: one line per check, then the findings."""
    lines = ["safe-distance verification", "method: " + " ".join(report["method"].split())]
    for check in report["checks"]:
        lines.append(f"[{'PASS' if check['passed'] else 'FAIL'}] {check['name']}: {check['detail']}")
    lines.append("findings (the paper's printed formulas on the same simulation, and notes):")
    for name, finding in report["findings"].items():
        if "skipped" in finding and name.startswith("paper"):
            lines.append(f"  {name}: not defined for these limits ({finding['skipped'].split(';')[0]})")
        elif "skipped" in finding:
            lines.append(f"  {name}: skipped, {finding['skipped']}")
        elif "unsafe_points" in finding:
            lines.append(
                f"  {name}: collision from d_safe+delta at {finding['unsafe_points']} of "
                f"{finding['points']} points; needlessly large (no collision from d_safe-delta) at "
                f"{finding['loose_points']}; under the requirement by up to {finding['max_underestimate_m']:.2f} m"
            )
        else:
            for set_name, pit in finding.items():
                lines.append(
                    f"  {name} [{set_name}]: at dt={pit['dt_s']:g} s, delta={pit['delta_m']:g} m, "
                    f"t_react={pit['t_react_s']:g} s it misses {pit['missed_collisions']} collisions and "
                    f"reports {pit['false_collisions']} false ones out of {pit['points']} manoeuvres"
                )
    lines.append("verdict: " + ("every check passed" if report["passed"] else "SOME CHECKS FAILED"))
    return "\n".join(lines)
