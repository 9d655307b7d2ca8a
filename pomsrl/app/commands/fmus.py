"""``pomsrl fmus build``: compile and zip pomsrl's own FMUs (:mod:`pomsrl.fmus`)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pomsrl fmus build`` to the top-level parser."""
    fmus = subparsers.add_parser("fmus", help="build pomsrl's own FMUs from their C sources")
    actions = fmus.add_subparsers(dest="fmus_command", metavar="ACTION", required=True)
    build = actions.add_parser("build", help="compile and zip every model (incremental)")
    build.add_argument("--src", type=Path, default=None, help="model sources (default: the installed pomsrl.fmus)")
    build.add_argument(
        "--out", type=Path, default=None, help="output folder (default: $POMSRL_FMU_DIR, else ~/.cache/pomsrl/fmus)"
    )
    build.add_argument("--force", action="store_true", help="rebuild even if up to date")
    build.set_defaults(handler=_build)


def _build(args: argparse.Namespace) -> int:
    from pomsrl.fmus import build_all

    for result in build_all(src_dir=args.src, out_dir=args.out, force=args.force):
        print(f"{result.status:>10}  {result.path}")
    return 0
