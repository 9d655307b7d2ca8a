"""``pomsrl simulate``: one episode of a scenario (TOML) or an SSP system under a baseline controller."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from pomsrl.app.numbers import non_negative_float, seed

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
    simulate.add_argument("--seed", type=seed, default=0, help="episode seed (randomised start values)")
    simulate.add_argument("--out", type=Path, default=None, help="run folder (default: runs/simulate-<time>)")
    add_step_timeout(simulate)
    simulate.set_defaults(handler=_simulate)


def add_step_timeout(parser: argparse.ArgumentParser) -> None:
    """The watchdog's ``--step-timeout`` (pomsrl.app.supervise)."""
    from pomsrl.app.supervise import DEFAULT_STEP_TIMEOUT_S

    parser.add_argument(
        "--step-timeout",
        type=non_negative_float,
        default=DEFAULT_STEP_TIMEOUT_S,
        metavar="S",
        help="stop with an error naming the FMU when one FMI call takes longer than S seconds of wall "
        f"clock; a crashing FMU is reported too (a supervising process; default: {DEFAULT_STEP_TIMEOUT_S:g}; "
        "0 = no supervisor)",
    )


def _supervised(args: argparse.Namespace, out_dir: Path) -> int:
    """Run this command in a watched child (pomsrl.app.supervise); keep the trajectory if it dies."""
    import json

    from pomsrl.app import supervise
    from pomsrl.cosim.recording import recover
    from pomsrl.cosim.simulate import SPILL

    def keep_trajectory(error: str) -> None:
        rows = recover(out_dir / SPILL, out_dir)
        (out_dir / "summary.json").write_text(
            json.dumps({"out_dir": str(out_dir), "steps": max(rows - 1, 0), "error": error}, indent=2)
        )
        print(f"kept the trajectory so far ({rows} rows) in {out_dir}/trajectory.csv", file=sys.stderr)

    return supervise.run("simulate", [*args.argv, "--out", str(out_dir)], args.step_timeout, keep_trajectory)


def _simulate(args: argparse.Namespace) -> int:
    from pomsrl.app import supervise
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
    if args.step_timeout > 0 and args.entry_point and not supervise.is_child():
        return _supervised(args, out_dir)
    result = simulate(
        scenario,
        controller,
        name,
        seed=args.seed,
        out_dir=out_dir,
        plot=plot_car_following if car_following else None,
        spill=supervise.is_child(),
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
