"""Subcommands of the co-simulation package: ``pomsrl fmus build`` and ``pomsrl simulate``."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the co-simulation subcommands to the top-level parser."""
    fmus = subparsers.add_parser("fmus", help="build the vehicle FMUs from their C sources")
    fmus_sub = fmus.add_subparsers(dest="fmus_command", metavar="ACTION", required=True)
    build = fmus_sub.add_parser("build", help="compile and zip every model under fmus/")
    build.add_argument("--src", type=Path, default=None, help="model sources (default: fmus/)")
    build.add_argument("--out", type=Path, default=None, help="output folder (default: build/fmus/)")
    build.add_argument("--force", action="store_true", help="rebuild even if up to date")
    build.set_defaults(handler=_fmus_build)


def _fmus_build(args: argparse.Namespace) -> int:
    from cosim import build_fmus

    built = build_fmus.build_all(src_dir=args.src, out_dir=args.out, force=args.force)
    for result in built:
        print(f"{result.status:>10}  {result.path}")
    return 0
