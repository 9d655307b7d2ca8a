"""A supervisor's view of the FMU calls of another process: which instance, which step, alive?

An FMU is native code: one that never returns from ``doStep`` cannot be interrupted from
Python, and one that segfaults takes its process with it. So a *supervisor* process
(:mod:`pomsrl.app.supervise` for ``pomsrl simulate``/``train``, :func:`pomsrl.cosim.service.supervise`
for ``pomsrl cosim serve``) watches a small shared memory block that the master
(:class:`~pomsrl.cosim.master.CoSimulation`) writes as it goes:

    int64[0]  slot of the instance whose FMI calls are under way, -1 outside any call
    int64[1]  episode (the cosim service writes it from the request)
    int64[2]  step reached
    int64[3]  heartbeat: +1 per step or reset
    int64[4]  slots registered (below)

followed by one 256-byte record per instance slot, ``instance<TAB>fmu file<TAB>dt`` (UTF-8),
which every CoSimulation of the watched process registers when it is built. When slot and
heartbeat stay the same for longer than the step limit, the instance hangs; when the process
dies from a signal, the slot names the instance that killed it. Cost: three integer stores
per instance and step (measured in docs/scenarios.md, "Watchdog").

The watched process finds the file through ``$POMSRL_WATCH`` (set by the supervisor).
"""

from __future__ import annotations

import ctypes
import mmap
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pomsrl.cosim.master import CoSimulation

ENV = "POMSRL_WATCH"
"""Environment variable naming the watch file of a supervised process."""
HEADER = 8
MAX_SLOTS = 512
RECORD = 256
SIZE = HEADER * 8 + MAX_SLOTS * RECORD

Progress = ctypes.Array[ctypes.c_int64]

_attached: tuple[mmap.mmap, Progress] | None = None


@dataclass(frozen=True)
class Where:
    """The instance a watched process was in, as the supervisor reads it."""

    instance: str
    fmu: str
    dt: float
    step: int

    def describe(self) -> str:
        return (
            f"instance {self.instance!r} ({self.fmu}) during step {self.step + 1} "
            f"(from t = {self.step * self.dt:g} s; steps 1-{self.step} were completed)"
        )


class WatchFile:
    """The supervisor's side: creates the file and reads it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            with open(path, "wb") as handle:
                handle.write(bytes(SIZE))
        except OSError as error:  # a full disk: the write's error names no file
            raise OSError(error.errno, error.strerror, str(path)) from error
        self._handle = open(path, "r+b")  # noqa: SIM115 (kept open for the mmap's life)
        self._map = mmap.mmap(self._handle.fileno(), SIZE)
        self.progress = (ctypes.c_int64 * HEADER).from_buffer(self._map)
        self.progress[0] = -1

    def state(self) -> tuple[int, int]:
        """(slot, heartbeat): unchanged while slot >= 0 means a call has not returned."""
        return int(self.progress[0]), int(self.progress[3])

    def where(self, slot: int | None = None) -> Where | None:
        """The instance of ``slot`` (default: the current one), or None outside any FMU call."""
        slot = int(self.progress[0]) if slot is None else slot
        if not 0 <= slot < min(int(self.progress[4]), MAX_SLOTS):
            return None
        raw = self._map[HEADER * 8 + slot * RECORD : HEADER * 8 + (slot + 1) * RECORD].rstrip(b"\0")
        instance, fmu, dt = raw.decode("utf-8", "replace").split("\t")
        return Where(instance, fmu, float(dt), int(self.progress[2]))

    def close(self) -> None:
        del self.progress
        self._map.close()
        self._handle.close()
        self.path.unlink(missing_ok=True)


def attach(sim: CoSimulation) -> tuple[Progress, int] | None:
    """Register ``sim``'s instances in this process's watch file; (progress, first slot), or None
    when no supervisor watches this process."""
    global _attached
    path = os.environ.get(ENV)
    if not path:
        return None
    if _attached is None:
        handle = open(path, "r+b")  # noqa: SIM115 (the mapping outlives it)
        mapping = mmap.mmap(handle.fileno(), SIZE)
        handle.close()
        _attached = (mapping, (ctypes.c_int64 * HEADER).from_buffer(mapping))
    mapping, progress = _attached
    base = int(progress[4])
    for offset, (name, instance) in enumerate(sim.instances.items()):
        slot = base + offset
        if slot >= MAX_SLOTS:
            return None  # more instances than records: this CoSimulation goes unwatched
        record = f"{name}\t{instance.path.name}\t{sim.dt!r}".encode()[: RECORD - 1]
        start = HEADER * 8 + slot * RECORD
        mapping[start : start + RECORD] = record.ljust(RECORD, b"\0")
    progress[4] = base + len(sim.instances)
    return progress, base
