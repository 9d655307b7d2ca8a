"""``pomsrl simulate``: one episode of a scenario (TOML) or an SSP system under a baseline controller."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

AUTO = "auto"
"""The default controller: IDM for a car-following scenario (signals d_f, d_b, v), else constant."""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pomsrl simulate`` to the top-level parser."""
    from pomsrl.carfollowing.controllers import CONTROLLERS

    simulate = subparsers.add_parser(
        "simulate", help="run one episode of a scenario or an SSP system with a baseline controller"
    )
    simulate.add_argument(
        "scenario",
        nargs="?",
        default="car_following",
        help="scenario TOML, an SSP system (.ssp), or the name of a shipped scenario (default: car_following)",
    )
    simulate.add_argument(
        "--controller",
        default=AUTO,
        choices=(AUTO, *CONTROLLERS),
        help="baseline controller of the actions (default: auto = idm for a car-following scenario, else constant)",
    )
    simulate.add_argument("--seed", type=int, default=0, help="episode seed (randomised start values)")
    simulate.add_argument("--out", type=Path, default=None, help="run folder (default: runs/simulate-<time>)")
    simulate.set_defaults(handler=_simulate)


def _simulate(args: argparse.Namespace) -> int:
    from pomsrl.carfollowing.controllers import make_controller
    from pomsrl.carfollowing.defaults import scenario_file
    from pomsrl.carfollowing.plots import CAR_FOLLOWING_SIGNALS, plot_car_following
    from pomsrl.cosim.scenario import load_scenario
    from pomsrl.cosim.simulate import simulate
    from pomsrl.fmus import ensure_built

    scenario = load_scenario(scenario_file(args.scenario))
    ensure_built(instance.fmu for instance in scenario.instances.values())
    car_following = set(scenario.signals) >= CAR_FOLLOWING_SIGNALS
    name = args.controller if args.controller != AUTO else "idm" if car_following else "constant"
    controller = make_controller(name, tuple(scenario.signals), scenario.actions)
    out_dir = args.out or Path("runs") / f"simulate-{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    result = simulate(
        scenario,
        controller,
        name,
        seed=args.seed,
        out_dir=out_dir,
        plot=plot_car_following if car_following else None,
    )
    ending = (
        f"terminated by {result.terminated_by}"
        if result.terminated_by
        else "failed"
        if result.error
        else "reached the stop time"
    )
    print(f"{scenario.name}: {result.steps} steps, t = {result.end_time:g} s, {ending} ({name} controller)")
    for signal, value in result.min_signals.items():
        print(f"  min {signal:<12} {value:10.3f}")
    print(f"wrote {out_dir}/ (trajectory.csv, trajectory.npz, {result.plot}, config.toml, summary.json)")
    if result.error:
        print(f"error: {result.error}")
        return 1
    return 0
