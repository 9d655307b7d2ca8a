"""The ``pomsrl`` command line: a thin shell over the library.

Each command family is a module of :mod:`pomsrl.app.commands` with a
``register(subparsers)`` function; heavy imports happen inside the command
handlers, so ``pomsrl --help`` stays fast. Library code never prints: only the
handlers do, and a :class:`~pomsrl.errors.PomsrlError` becomes a one-paragraph
message on stderr and exit status 1. SIGTERM, like SIGINT, becomes an exception, so that a
stopped command closes what it opened (FMUs and their extracted copies) and says how it ended;
a reader that leaves early (``pomsrl simulate | head``) ends it quietly (:mod:`pomsrl.app.streams`).
"""

from __future__ import annotations

import argparse
import errno
import faulthandler
import importlib
import os
import signal
import sys
from collections.abc import Sequence
from types import FrameType

from pomsrl import __version__, logsetup
from pomsrl.app import streams
from pomsrl.errors import PomsrlError

# Modules that add subcommands, in the order they appear in --help.
COMMAND_MODULES: tuple[str, ...] = tuple(
    f"pomsrl.app.commands.{name}"
    for name in (
        "fmus",
        "simulate",
        "scenario",
        "train",
        "evaluate",
        "spec",
        "derive",
        "experiment",
        "serve",
        "demo",
        "router",
    )
)


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every package's subcommands."""
    parser = argparse.ArgumentParser(
        prog="pomsrl",
        description="Co-simulation toolchain for safe RL guided by pSTL online monitoring.",
    )
    parser.add_argument("--version", action="version", version=f"pomsrl {__version__}")
    parser.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="more log output: -v what pomsrl does, -vv its debug detail, -vvv also the libraries' own",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    _remember_parsers(parser)
    return parser


def _remember_parsers(parser: argparse.ArgumentParser) -> None:
    """Let every (sub)command's namespace name its own parser, so an error shows its usage.

    argparse reports arguments no subcommand knows from the top-level parser, whose usage
    (``pomsrl [-h] [--version] [-v] COMMAND ...``) does not help with ``pomsrl simulate --bogus``.
    A subcommand's defaults override its parent's, so the innermost parser reached wins.
    """
    parser.set_defaults(command_parser=parser)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                _remember_parsers(child)


class Terminated(BaseException):
    """SIGTERM, raised in the main thread as KeyboardInterrupt is for SIGINT.

    Killed by the signal's default action, a command left the FMU copies fmpy had extracted in
    the temporary folder and said nothing; as an exception, ``finally`` blocks and context
    managers run first. A BaseException, so that no ``except Exception`` swallows it.
    """


def _terminate(_number: int, _frame: FrameType | None) -> None:
    # once: a SIGTERM to the whole process group reaches a supervised child twice (directly and
    # passed on by its supervisor), and the second must not cut its cleanup short (a handler,
    # not SIG_IGN, which processes started during the cleanup would inherit)
    signal.signal(signal.SIGTERM, lambda _number, _frame: None)
    raise Terminated


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pomsrl`` console script; returns the exit status."""
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown:
        args.command_parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    args.argv = list(sys.argv[1:] if argv is None else argv)  # a supervised command re-runs itself with them
    # simulate/train supervise themselves only as the process's own command line: a caller of
    # main(argv) in Python (tests, notebooks) has registrations a fresh interpreter would lack
    args.entry_point = argv is None
    args.next_step = ""  # what to do after an interruption, set by a command that can continue (train)
    from pomsrl.cosim import watch

    if os.environ.get(watch.ENV) and not faulthandler.is_enabled() and sys.__stderr__ is not None:
        faulthandler.enable(sys.__stderr__)  # a supervised child: an FMU crash leaves its Python stack
    logsetup.configure(args.verbose)
    if args.entry_point:  # the process is this command's (a caller of main(argv) keeps its own handlers)
        signal.signal(signal.SIGTERM, _terminate)
    try:
        status = int(args.handler(args) or 0)
        sys.stdout.flush()  # a pipe closed early fails here, not at exit where nothing could catch it
        return status
    except PomsrlError as error:
        print(f"pomsrl {args.command}: error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"pomsrl {args.command}: interrupted{_then(args)}", file=sys.stderr)
        return 128 + signal.SIGINT
    except Terminated:
        print(f"pomsrl {args.command}: stopped by SIGTERM{_then(args)}", file=sys.stderr)
        return 128 + signal.SIGTERM
    except BrokenPipeError:
        gone = [stream for stream in (sys.stdout, sys.stderr) if streams.discard_if_gone(stream)]
        if not gone:  # some other pipe: a real error
            raise
        return streams.BROKEN_PIPE_STATUS
    except OSError as error:  # a read-only or full output folder, a missing file: say which and why
        if error.filename is None:
            raise
        print(f"pomsrl {args.command}: error: {describe_os_error(error)}", file=sys.stderr)
        return 1


def _then(args: argparse.Namespace) -> str:
    return f"; {args.next_step}" if args.next_step else ""


def describe_os_error(error: OSError) -> str:
    """What the system refused, on which file, and what to do (no traceback for a user's folder)."""
    path = error.filename
    reason = error.strerror or str(error)
    hint = {
        errno.EACCES: "the folder is not writable by you: choose another --out or fix its permissions",
        errno.EROFS: "the file system is read-only: choose another --out",
        errno.EPERM: "the folder is not writable by you: choose another --out or fix its permissions",
        errno.ENOSPC: "the disk is full: free space or choose another --out",
        errno.EDQUOT: "your disk quota is used up: free space or choose another --out",
        errno.EFBIG: "the file would exceed the largest file allowed (ulimit -f): raise it or choose another --out",
        errno.ENOENT: "check the path",
    }.get(error.errno or 0, "check the path and its permissions")
    return f"cannot use {path}: {reason}; {hint} (what was written before is kept)"


if __name__ == "__main__":
    sys.exit(main())
