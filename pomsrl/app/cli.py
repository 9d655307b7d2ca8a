"""The ``pomsrl`` command line: a thin shell over the library.

Each command family is a module of :mod:`pomsrl.app.commands` with a
``register(subparsers)`` function; heavy imports happen inside the command
handlers, so ``pomsrl --help`` stays fast. Library code never prints: only the
handlers do, and a :class:`~pomsrl.errors.PomsrlError` becomes a one-paragraph
message on stderr and exit status 1.
"""

from __future__ import annotations

import argparse
import errno
import faulthandler
import importlib
import logging
import os
import sys
from collections.abc import Sequence

from pomsrl import __version__
from pomsrl.errors import PomsrlError

# Modules that add subcommands, in the order they appear in --help.
COMMAND_MODULES: tuple[str, ...] = tuple(
    f"pomsrl.app.commands.{name}"
    for name in ("fmus", "simulate", "scenario", "train", "spec", "derive", "experiment", "serve", "demo", "router")
)


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every package's subcommands."""
    parser = argparse.ArgumentParser(
        prog="pomsrl",
        description="Co-simulation toolchain for safe RL guided by pSTL online monitoring.",
    )
    parser.add_argument("--version", action="version", version=f"pomsrl {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-v info, -vv debug)")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pomsrl`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # a supervised command re-runs itself with them
    # simulate/train supervise themselves only as the process's own command line: a caller of
    # main(argv) in Python (tests, notebooks) has registrations a fresh interpreter would lack
    args.entry_point = argv is None
    from pomsrl.cosim import watch

    if os.environ.get(watch.ENV) and not faulthandler.is_enabled() and sys.__stderr__ is not None:
        faulthandler.enable(sys.__stderr__)  # a supervised child: an FMU crash leaves its Python stack
    level = {0: logging.WARNING, 1: logging.INFO}.get(args.verbose, logging.DEBUG)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.handler(args) or 0)
    except PomsrlError as error:
        print(f"pomsrl {args.command}: error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"pomsrl {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as error:  # a read-only or full output folder, a missing file: say which and why
        if error.filename is None:
            raise
        print(f"pomsrl {args.command}: error: {describe_os_error(error)}", file=sys.stderr)
        return 1


def describe_os_error(error: OSError) -> str:
    """What the system refused, on which file, and what to do (no traceback for a user's folder)."""
    path = error.filename
    reason = error.strerror or str(error)
    hint = {
        errno.EACCES: "the folder is not writable by you: choose another --out or fix its permissions",
        errno.EROFS: "the file system is read-only: choose another --out",
        errno.EPERM: "the folder is not writable by you: choose another --out or fix its permissions",
        errno.ENOSPC: "the disk is full: free space or choose another --out",
        errno.ENOENT: "check the path",
    }.get(error.errno or 0, "check the path and its permissions")
    return f"cannot use {path}: {reason}; {hint} (what was written before is kept)"


if __name__ == "__main__":
    sys.exit(main())
