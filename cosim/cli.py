"""Subcommands of the co-simulation package: ``pomsrl fmus build`` and ``pomsrl simulate``."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

DEFAULT_SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "car_following.toml"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the co-simulation subcommands to the top-level parser."""
    fmus = subparsers.add_parser("fmus", help="build the vehicle FMUs from their C sources")
    fmus_sub = fmus.add_subparsers(dest="fmus_command", metavar="ACTION", required=True)
    build = fmus_sub.add_parser("build", help="compile and zip every model under fmus/")
    build.add_argument("--src", type=Path, default=None, help="model sources (default: fmus/)")
    build.add_argument("--out", type=Path, default=None, help="output folder (default: build/fmus/)")
    build.add_argument("--force", action="store_true", help="rebuild even if up to date")
    build.set_defaults(handler=_fmus_build)

    simulate = subparsers.add_parser(
        "simulate", help="run one episode of a scenario with a baseline controller"
    )
    simulate.add_argument("scenario", type=Path, nargs="?", default=DEFAULT_SCENARIO,
                          help="scenario TOML (default: scenarios/car_following.toml)")
    simulate.add_argument("--controller", default="idm", help="baseline ego controller: idm or constant")
    simulate.add_argument("--seed", type=int, default=0, help="episode seed (randomised start values)")
    simulate.add_argument("--out", type=Path, default=None, help="run folder (default: runs/simulate-<time>)")
    simulate.set_defaults(handler=_simulate)


def _fmus_build(args: argparse.Namespace) -> int:
    from cosim import build_fmus

    built = build_fmus.build_all(src_dir=args.src, out_dir=args.out, force=args.force)
    for result in built:
        print(f"{result.status:>10}  {result.path}")
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from cosim.controllers import make_controller
    from cosim.scenario import load_scenario
    from cosim.simulate import simulate

    scenario = load_scenario(args.scenario)
    controller = make_controller(args.controller, tuple(scenario.signals))
    out_dir = args.out or Path("runs") / f"simulate-{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    result = simulate(scenario, controller, args.controller, seed=args.seed, out_dir=out_dir)
    ending = (f"terminated by {result.terminated_by}" if result.terminated_by
              else "failed" if result.error else "reached the stop time")
    print(f"{scenario.name}: {result.steps} steps, t = {result.end_time:g} s, {ending}")
    for name, value in result.min_signals.items():
        print(f"  min {name:<12} {value:10.3f}")
    print(f"wrote {out_dir}/ (trajectory.csv, trajectory.npz, car_following.png, config.toml, summary.json)")
    if result.error:
        print(f"error: {result.error}")
        return 1
    return 0
