"""``pomsrl cosim serve``: the co-simulation as a Zenoh service (cosim.service)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.cli import DEFAULT_SCENARIO
from pomsrl.transport.session import add_arguments as add_zenoh_arguments


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pomsrl cosim serve`` to the top-level parser."""
    cosim = subparsers.add_parser("cosim", help="the co-simulation as a process over Zenoh")
    actions = cosim.add_subparsers(dest="cosim_command", metavar="ACTION", required=True)
    serve = actions.add_parser("serve", help="step the FMUs of one worker on request (docs/protocol.md)")
    serve.add_argument("scenario", type=Path, nargs="?", default=DEFAULT_SCENARIO,
                       help="scenario TOML (default: scenarios/car_following.toml)")
    serve.add_argument("--envs", type=int, default=1,
                       help="environments of this worker, stepped together by batch messages (default: 1)")
    add_service_arguments(serve)
    serve.set_defaults(handler=_serve)


def add_service_arguments(parser: argparse.ArgumentParser) -> None:
    """Options every pomsrl service shares: run/worker names, lifetime, Zenoh endpoints."""
    parser.add_argument("--run", default="default", help="run name: the key prefix pomsrl/<run>/ (default: default)")
    parser.add_argument("--worker", default="0", help="worker name within the run (default: 0)")
    parser.add_argument("--lifetime", type=float, default=None, metavar="S",
                        help="stop after S seconds (default: until SIGTERM/SIGINT)")
    add_zenoh_arguments(parser)


def _serve(args: argparse.Namespace) -> int:
    import logging

    from cosim.service import CosimServiceConfig, supervise
    from pomsrl.transport.session import settings_from_args

    config = CosimServiceConfig(str(args.scenario), args.run, args.worker, settings_from_args(args), args.lifetime,
                                args.envs)
    return supervise(config, logging.getLogger().level)
