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

import codecs
import os
import stat
from collections.abc import Callable, Mapping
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

    ``pomsrl:NAME.fmu`` resolves in :func:`fmu_dir`, and must stay there (``pomsrl:../x.fmu``
    is refused with ValueError); any other location is a path, relative to ``base_dir`` (the
    scenario file's folder) unless absolute.
    """
    if location.startswith(BUILTIN_FMU_PREFIX):
        name = location[len(BUILTIN_FMU_PREFIX) :]
        folder = fmu_dir().resolve()
        if not name or Path(name).is_absolute() or ".." in Path(name).parts:
            raise ValueError(
                f"{location!r} names a file outside pomsrl's FMU folder {folder}; a {BUILTIN_FMU_PREFIX} location is "
                f"the name of one of pomsrl's own FMUs (e.g. {BUILTIN_FMU_PREFIX}Vehicle.fmu, "
                f"{BUILTIN_FMU_PREFIX}fmi3/Vehicle.fmu); give any other FMU as a path"
            )
        return (folder / name).resolve()
    return (base_dir / Path(location).expanduser()).resolve()


def file_kind(path: Path) -> str | None:
    """What ``path`` is, in words ("a regular file", "a named pipe (FIFO)", ...); None if nothing is there.

    Read with ``stat``, never by opening: opening a FIFO blocks until a writer comes.
    """
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return None
    except OSError as error:  # a loop of links, a name too long, a folder not readable
        return f"unreadable ({error.strerror})"
    kinds = (
        (stat.S_ISREG, REGULAR_FILE),
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a named pipe (FIFO)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    )
    return next((name for test, name in kinds if test(mode)), "not a regular file")


def shipped(folder: Path) -> dict[str, Path]:
    """The TOML files of a shipped folder by name (file name without ``.toml``)."""
    return {path.stem: path for path in sorted(folder.glob("*.toml"))}


def find_file(
    name_or_path: str | Path, files: Mapping[str, Path], kind: str, error: Callable[[str], Exception]
) -> Path:
    """A path as given if it exists, else the shipped file of that name (``files``); else ``error``
    raised naming both (``kind`` says what was looked for: "scenario", "task")."""
    path = Path(name_or_path).expanduser()
    if path.is_file():
        return path.resolve()
    if str(name_or_path) in files:
        return files[str(name_or_path)]
    what = file_kind(path)
    if what is not None:  # something is there, but no file to read: say what it is
        raise error(f"{kind} {path}: it is {what}, not a regular file; give a {kind} TOML file")
    raise error(
        f"{kind} {str(name_or_path)!r}: no such file (looked for {path.resolve()}) and no shipped {kind} of "
        f"that name (shipped: {', '.join(files) or 'none'})"
    )


REGULAR_FILE = "a regular file"
MAX_TEXT_BYTES = 256 * 2**20
"""Largest text input read whole (a scenario, a config, a trace): 256 MiB."""


def read_text(path: Path, what: str, error: Callable[[str], Exception], max_bytes: int = MAX_TEXT_BYTES) -> str:
    """The UTF-8 text of the regular file ``path`` (a UTF-8 BOM skipped), or ``error(message)`` raised.

    ``what`` names the file in the message ("scenario file", "trace file"). Refused, each saying
    what the file is instead: nothing there, a directory, a FIFO or a device (which would hang or
    never end), a file over ``max_bytes``, UTF-16 text, a binary file, bytes that are not UTF-8.
    """
    kind = file_kind(path)
    if kind is None:
        raise error(f"{what} {path} does not exist")
    if kind != REGULAR_FILE:
        raise error(f"{what} {path} is {kind}, not a regular file; give the path of a file")
    try:
        with path.open("rb") as handle:
            data = handle.read(max_bytes + 1)
    except OSError as failure:
        raise error(f"{what} {path} cannot be read: {failure.strerror}") from None
    if len(data) > max_bytes:
        raise error(f"{what} {path} is larger than {max_bytes / 2**20:g} MiB; that is not a file pomsrl reads whole")
    if data.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)) or _looks_utf16(data):
        raise error(f"{what} {path} is not UTF-8 text: it is UTF-16; save it as UTF-8")
    if b"\x00" in data:
        offset = data.index(b"\x00")
        raise error(f"{what} {path} is not UTF-8 text: it is a binary file (a NUL byte at offset {offset})")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as failure:
        raise error(
            f"{what} {path} is not UTF-8 text (byte {failure.start}: {failure.reason}); save it as UTF-8"
        ) from None


def _looks_utf16(data: bytes) -> bool:
    """Text of ASCII characters in UTF-16 without a BOM: every other byte NUL."""
    head = data[: 512 - 512 % 2]
    half = len(head) // 2
    return half >= 2 and (head[1::2].count(0) == half or head[0::2].count(0) == half)
