"""``pomsrl cosim serve`` and ``pomsrl monitor serve``: the two services of the distributed run.

The services themselves are generic (:mod:`pomsrl.cosim.service`, :mod:`pomsrl.monitor.service`);
here the command line fills in the case study's defaults: the shipped scenario, the default
spec, and the safe distances ``d_f_safe``/``d_b_safe`` with the limits the scenario states.
"""

from __future__ import annotations

import argparse

from pomsrl.app.numbers import fraction, non_negative_float, positive_float, positive_int
from pomsrl.transport.session import add_arguments as add_zenoh_arguments


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pomsrl cosim serve`` and ``pomsrl monitor serve`` to the top-level parser."""
    from pomsrl.carfollowing.defaults import SPECS

    cosim = subparsers.add_parser("cosim", help="the co-simulation as a process over Zenoh")
    actions = cosim.add_subparsers(dest="cosim_command", metavar="ACTION", required=True)
    serve = actions.add_parser("serve", help="step the FMUs of one worker on request (docs/protocol.md)")
    serve.add_argument(
        "scenario",
        nargs="?",
        default="car_following",
        help="scenario TOML, or the name of a shipped one (default: car_following)",
    )
    serve.add_argument(
        "--envs",
        type=int,
        default=1,
        help="environments of this worker, stepped together by batch messages (default: 1)",
    )
    serve.add_argument("--run", default="default", help="run name: the key prefix pomsrl/<run>/ (default: default)")
    serve.add_argument("--worker", default="0", help="worker name within the run (default: 0)")
    serve.add_argument(
        "--step-timeout",
        type=non_negative_float,
        default=10.0,
        metavar="S",
        help="kill the FMU process and report the instance when one FMI call takes longer than S seconds (default: 10)",
    )
    _add_lifetime(serve)
    serve.set_defaults(handler=_serve_cosim)

    monitor = subparsers.add_parser("monitor", help="the pSTL monitor as a process over Zenoh")
    actions = monitor.add_subparsers(dest="monitor_command", metavar="ACTION", required=True)
    serve = actions.add_parser("serve", help="answer the signals of every run and worker with robustness")
    serve.add_argument(
        "--spec", default="default", help=f"pSTL formula, or a named spec: {', '.join(SPECS)} (default: default)"
    )
    serve.add_argument(
        "--task",
        default=None,
        metavar="NAME_OR_PATH",
        help="monitor a task's spec and derived signals (docs/tasks.md) instead of --spec and the safe distances",
    )
    serve.add_argument(
        "--derived",
        action="append",
        default=[],
        metavar="'NAME = EXPR'",
        help="a derived signal as an expression of received signals (repeatable)",
    )
    serve.add_argument(
        "--scenario",
        default="car_following",
        help="scenario whose start values state the safe distances' limits (default: car_following)",
    )
    serve.add_argument(
        "--safe-distances",
        "--safe-distance",  # the former spelling of this command, kept as an alias
        dest="safe_distances",
        default="derived",
        choices=("derived", "paper", "none"),
        help="formulas behind d_f_safe/d_b_safe, or none (default: derived)",
    )
    serve.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a SafeDistanceParams field, e.g. t_react=1.2 (repeatable)",
    )
    serve.add_argument("--max-workers", type=positive_int, default=4096, help="bound on live episode states")
    serve.add_argument(
        "--max-state-mb",
        type=positive_float,
        default=64.0,
        help="bound on the memory of all episode states (least recently used dropped beyond it; default: 64)",
    )
    serve.add_argument(
        "--inject-delay",
        type=non_negative_float,
        default=0.0,
        metavar="S",
        help="fault injection: delay each reply by a random time up to S seconds",
    )
    serve.add_argument(
        "--inject-stale",
        type=fraction,
        default=0.0,
        metavar="P",
        help="fault injection: with probability P send a forged stale reply first",
    )
    _add_lifetime(serve)
    serve.set_defaults(handler=_serve_monitor)


def _add_lifetime(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--lifetime",
        type=positive_float,
        default=None,
        metavar="S",
        help="stop after S seconds (default: until SIGTERM/SIGINT)",
    )
    add_zenoh_arguments(parser)


def _serve_cosim(args: argparse.Namespace) -> int:
    from pomsrl.carfollowing.defaults import scenario_file
    from pomsrl.cosim.scenario import load_scenario
    from pomsrl.cosim.service import CosimServiceConfig, supervise
    from pomsrl.fmus import ensure_built
    from pomsrl.transport.session import settings_from_args

    scenario = scenario_file(args.scenario)
    ensure_built(instance.fmu for instance in load_scenario(scenario).instances.values())
    config = CosimServiceConfig(
        str(scenario),
        args.run,
        args.worker,
        settings_from_args(args, "cosim"),
        args.lifetime,
        args.envs,
        args.step_timeout,
    )
    return supervise(config, args.verbose)


def parse_params(items: list[str]) -> dict[str, float]:
    """``NAME=NUMBER`` items as a table, refused with the expected form."""
    from pomsrl.monitor.errors import MonitorError

    params = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            params[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise MonitorError(f"--param {item!r}: write NAME=NUMBER, e.g. t_react=1.2")
    return params


def _serve_monitor(args: argparse.Namespace) -> int:
    from pomsrl.carfollowing.defaults import resolve_spec, scenario_file
    from pomsrl.carfollowing.safety import SafeDistanceParams, safe_distance_signals
    from pomsrl.cosim.scenario import load_scenario
    from pomsrl.monitor import expression_signal
    from pomsrl.monitor.service import FaultInjection, MonitorServiceConfig, serve
    from pomsrl.transport.session import settings_from_args

    if args.task is not None:
        from pomsrl.tasks import load_task

        task = load_task(args.task)
        spec_text, texts, variant = task.spec, [*task.derived, *args.derived], None
        provided = task.provided_signals()
    else:
        spec = resolve_spec(args.spec)
        spec_text, texts, variant = spec.text, args.derived, spec.safe_distance_variant(args.safe_distances)
        provided = []
    derived = [expression_signal(text).as_derived() for text in texts] + provided
    if variant is not None:
        params = SafeDistanceParams.from_scenario(
            load_scenario(scenario_file(args.scenario)), parse_params(args.param), "--param"
        )
        derived += safe_distance_signals(params, variant)
    config = MonitorServiceConfig(
        spec=spec_text,
        derived=tuple(derived),
        zenoh=settings_from_args(args, "monitor"),
        max_workers=args.max_workers,
        max_state_mb=args.max_state_mb,
        lifetime_s=args.lifetime,
        faults=FaultInjection(args.inject_delay, args.inject_stale),
    )
    serve(config, ready=lambda where: print(f"monitor ready: {where}", flush=True))
    return 0
