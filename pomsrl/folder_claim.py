"""One writer per folder: the process that writes a run folder, or a comparison's ``--out``, claims it
first, so that a second one started on the same folder is refused before it touches anything.

Two writers of one folder destroy each other's data without an error of their own: two
``pomsrl experiment compare`` on one ``--out`` each restart the other's packs (a pack that has
committed no checkpoint yet is removed and started afresh), and a resumed run cuts its metrics
back to its checkpoint while the first one appends to them. The claim is an advisory ``flock``
on a file in the folder, held until the claiming process releases it or exits: the kernel drops
it when the process dies, however it dies, so a killed run never leaves a stale claim behind (a
pid file alone would). The file holds the holder's pid and what it is, for the refusal's message.
"""

from __future__ import annotations

import fcntl
import os
import time
from pathlib import Path
from types import TracebackType

from pomsrl.errors import PomsrlError

CLAIM_NAME = ".pomsrl-claim"
"""The file in a claimed folder; it stays when the claim ends (removing it could split a later claim)."""


PATIENCE_S = 3.0
"""How long a claim waits for the holder before refusing. A killed command's supervised training
is killed with it a moment later (the kernel's parent-death signal), and a retried task (Ray) or
a resume typed right after ``kill -9`` should get the folder then, not a refusal."""


class FolderInUseError(PomsrlError):
    """Another process writes the folder now."""


class FolderClaim:
    """A held claim on one folder; ends with :meth:`release` or the ``with`` block."""

    def __init__(self, folder: Path, descriptor: int) -> None:
        self.folder = folder
        self._descriptor: int | None = descriptor

    def release(self) -> None:
        """End the claim (closing the file drops the lock); a second call does nothing."""
        if self._descriptor is not None:
            os.close(self._descriptor)
            self._descriptor = None

    def __enter__(self) -> FolderClaim:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.release()


def _lock_within(descriptor: int, patience_s: float) -> None:
    """Take the exclusive lock, trying every 50 ms for ``patience_s``; BlockingIOError after that."""
    deadline = time.monotonic() + patience_s
    while True:
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            if time.monotonic() >= deadline:
                raise
            time.sleep(0.05)


def claim_folder(folder: str | Path, holder: str, patience_s: float = PATIENCE_S) -> FolderClaim:
    """Claim ``folder`` (created if missing) for this process, or refuse if another process holds it.

    :param holder: what this process is, for the message another one gets ("pomsrl train",
        "pomsrl experiment compare").
    :param patience_s: how long to wait for a holder that may be on its way out before refusing.
    :raises FolderInUseError: naming the holder's pid and what it is, and what to do.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    descriptor = os.open(folder / CLAIM_NAME, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        _lock_within(descriptor, patience_s)
    except BlockingIOError:
        other = os.pread(descriptor, 200, 0).decode(errors="replace").strip() or "unknown"
        os.close(descriptor)
        pid = other.split(",", 1)[0]
        raise FolderInUseError(
            f"{folder} is in use: another process writes it now (pid {other}); two writers of one folder would "
            f"overwrite each other's runs. Wait for it to finish, or stop it (kill {pid}: a training keeps its last "
            "checkpoint), then run this command again"
        ) from None
    except BaseException:
        os.close(descriptor)
        raise
    os.ftruncate(descriptor, 0)
    os.pwrite(descriptor, f"{os.getpid()}, {holder}\n".encode(), 0)
    return FolderClaim(folder, descriptor)


__all__ = ["CLAIM_NAME", "PATIENCE_S", "FolderClaim", "FolderInUseError", "claim_folder"]
