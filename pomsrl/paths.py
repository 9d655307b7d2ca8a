"""Where pomsrl keeps what it builds, and how a scenario names pomsrl's own FMUs.

Nothing pomsrl builds goes into the source tree or site-packages: compiled monitor kernels,
CasADi fast paths and the built FMUs live in one per-user cache, ``$POMSRL_CACHE`` (default
``~/.cache/pomsrl``), so an installed wheel works from any working directory. The FMUs can be
put elsewhere with ``$POMSRL_FMU_DIR`` (or ``pomsrl fmus build --out``).

A scenario refers to one of pomsrl's own FMUs as ``pomsrl:Vehicle.fmu`` (FMI 2.0) or
``pomsrl:fmi3/Vehicle.fmu`` (FMI 3.0): the name is resolved in :func:`fmu_dir`, so the same
scenario file works in a checkout, from a wheel, or copied anywhere.
"""

from __future__ import annotations

import os
from pathlib import Path

BUILTIN_FMU_PREFIX = "pomsrl:"
"""Prefix of an FMU location that names one of pomsrl's own built FMUs."""


def cache_dir() -> Path:
    """The per-user cache for everything pomsrl compiles (``$POMSRL_CACHE`` or ``~/.cache/pomsrl``)."""
    return Path(os.environ.get("POMSRL_CACHE") or Path.home() / ".cache" / "pomsrl")


def fmu_dir() -> Path:
    """Where ``pomsrl fmus build`` writes the FMUs and ``pomsrl:`` locations point to."""
    configured = os.environ.get("POMSRL_FMU_DIR")
    return Path(configured) if configured else cache_dir() / "fmus"


def builtin_fmu_path(name: str, fmi_version: int = 2) -> Path:
    """Path of one of pomsrl's own built FMUs, e.g. ``builtin_fmu_path("Vehicle", 3)``."""
    folder = fmu_dir() if fmi_version == 2 else fmu_dir() / f"fmi{fmi_version}"
    return folder / f"{name}.fmu"


def resolve_fmu_location(location: str, base_dir: Path) -> Path:
    """An absolute path for an FMU location as a scenario writes it.

    ``pomsrl:NAME.fmu`` resolves in :func:`fmu_dir`; any other location is a path, relative
    to ``base_dir`` (the scenario file's folder) unless absolute.
    """
    if location.startswith(BUILTIN_FMU_PREFIX):
        return (fmu_dir() / location[len(BUILTIN_FMU_PREFIX) :]).resolve()
    return (base_dir / Path(location).expanduser()).resolve()
