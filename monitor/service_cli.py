"""``pomsrl monitor serve``: the online monitor as a Zenoh service (monitor.service)."""

from __future__ import annotations

import argparse

from pomsrl.transport.session import add_arguments as add_zenoh_arguments


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pomsrl monitor serve`` to the top-level parser."""
    from monitor import DEFAULT_SPEC

    monitor = subparsers.add_parser("monitor", help="the pSTL monitor as a process over Zenoh")
    actions = monitor.add_subparsers(dest="monitor_command", metavar="ACTION", required=True)
    serve = actions.add_parser("serve", help="answer the signals of every run and worker with robustness")
    serve.add_argument("--spec", default=DEFAULT_SPEC, help="pSTL spec (default: the paper's formula 16)")
    serve.add_argument("--safe-distance", default="derived", choices=("derived", "paper"),
                       help="safe-distance formulas behind d_f_safe/d_b_safe (default: derived)")
    serve.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                       help="a SafeDistanceParams field, e.g. t_react=1.2 (repeatable)")
    serve.add_argument("--max-workers", type=int, default=4096, help="bound on live episode states")
    serve.add_argument("--lifetime", type=float, default=None, metavar="S",
                       help="stop after S seconds (default: until SIGTERM/SIGINT)")
    serve.add_argument("--inject-delay", type=float, default=0.0, metavar="S",
                       help="fault injection: delay each reply by a random time up to S seconds")
    serve.add_argument("--inject-stale", type=float, default=0.0, metavar="P",
                       help="fault injection: with probability P send a forged stale reply first")
    add_zenoh_arguments(serve)
    serve.set_defaults(handler=_serve)


def _params(items: list[str]) -> dict[str, float]:
    from monitor.errors import MonitorError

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


def _serve(args: argparse.Namespace) -> int:
    from monitor.service import FaultInjection, MonitorServiceConfig, serve
    from pomsrl.transport.session import settings_from_args

    config = MonitorServiceConfig(
        spec=args.spec, safe_distance=args.safe_distance, safe_distance_params=_params(args.param),
        zenoh=settings_from_args(args), max_workers=args.max_workers, lifetime_s=args.lifetime,
        faults=FaultInjection(args.inject_delay, args.inject_stale),
    )
    serve(config, ready=lambda: print("monitor ready", flush=True))
    return 0
