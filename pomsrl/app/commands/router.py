"""``pomsrl router``: a Zenoh router for the cosim, monitor and agent processes."""

from __future__ import annotations

import argparse

from pomsrl.app.numbers import positive_float
from pomsrl.transport.session import add_arguments


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pomsrl router`` to the top-level parser."""
    router = subparsers.add_parser("router", help="a Zenoh router (no zenohd needed) for processes on several hosts")
    router.add_argument(
        "--lifetime",
        type=positive_float,
        default=None,
        metavar="S",
        help="stop after S seconds (default: until SIGTERM/SIGINT)",
    )
    add_arguments(router)
    router.set_defaults(handler=_router)


def _router(args: argparse.Namespace) -> int:
    from pomsrl.transport.router import serve
    from pomsrl.transport.session import settings_from_args

    serve(
        settings_from_args(args, "router"),
        args.lifetime,
        ready=lambda where: print(f"router ready: {where}", flush=True),
    )
    return 0
