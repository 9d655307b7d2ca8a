"""A process that holds a folder's claim the way a training or a comparison does, for the tests of
one writer per folder (pomsrl.folder_claim): the claim is a lock of another process, so only a real
one can show what a second writer meets."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from process_waits import wait_while_running

from pomsrl.folder_claim import CLAIM_NAME

_CLAIM_THEN = (
    "import pathlib, sys, time; from pomsrl.folder_claim import claim_folder; "
    "folder = pathlib.Path(sys.argv[1]); claim = claim_folder(folder, sys.argv[2]); "
)


def claimed_by(folder: Path, pid: int) -> bool:
    """Whether ``folder``'s claim file names ``pid`` as its holder."""
    path = folder / CLAIM_NAME
    return path.exists() and path.read_text().startswith(f"{pid},")


def start_holder(folder: Path, holder: str, then: str, within_s: float) -> subprocess.Popen[bytes]:
    """Start a process that claims ``folder`` as ``holder``, then runs ``then`` (Python, with
    ``folder`` and ``time`` at hand) and exits; returns once the claim names it, or fails (the
    process killed) if that takes over ``within_s``."""
    process = subprocess.Popen([sys.executable, "-c", _CLAIM_THEN + then, str(folder), holder])
    try:
        wait_while_running(lambda: claimed_by(folder, process.pid), "the claim", process, within_s)
    except BaseException:
        process.kill()
        process.wait(within_s)
        raise
    return process
