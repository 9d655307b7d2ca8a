"""Compile the C kernel once per machine as a CPython extension and load it.

``kernel_module.c`` (the Python bindings) includes ``kernel.c`` (the monitor machine).
A CPython extension and not plain ctypes, because a ctypes call alone costs 0.5-0.8 us
here while the whole monitor step must stay under 1 us; ctypes still describes the
context struct, whose address the extension receives as an integer.

The shared library is cached under ``$POMSRL_CACHE`` (default ``~/.cache/pomsrl``) keyed by
a hash of the source and compiler flags, so only the first monitor on a machine pays the
~0.3 s compile; writes go to a temporary file and are renamed, so concurrent processes
never load a half-written library.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.machinery
import importlib.util
import logging
import os
import shutil
import subprocess
import sysconfig
import tempfile
from functools import lru_cache
from pathlib import Path
from types import ModuleType

from pomsrl.monitor.errors import KernelError
from pomsrl.paths import cache_dir

log = logging.getLogger(__name__)

SOURCES = (Path(__file__).with_name("kernel_module.c"), Path(__file__).with_name("kernel.c"))
MODULE = "_pstl_kernel"
# -ffp-contract=off: no fused multiply-add, so arithmetic rounds exactly as numpy does.
CFLAGS = ("-O2", "-shared", "-fPIC", "-ffp-contract=off", "-fno-fast-math", "-std=c99")

_I64P = ctypes.POINTER(ctypes.c_int64)
_F64P = ctypes.POINTER(ctypes.c_double)


class Context(ctypes.Structure):
    """Mirror of ``pstl_ctx`` in kernel.c (field order and types must match)."""

    _fields_ = [
        *(
            (name, ctypes.c_int64)
            for name in ("n_code", "n_pre", "n_mon", "n_slots", "n_inputs", "n_dstate", "n_istate", "root")
        ),
        ("code", _I64P),
        ("consts", _F64P),
        ("inputs", _F64P),
        ("slots", _F64P),
        ("dstate", _F64P),
        ("istate", _I64P),
        ("err", _I64P),
        ("count", ctypes.c_int64),
        ("last", ctypes.c_double),
    ]


def _compiler() -> str:
    for name in (os.environ.get("CC", ""), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    raise KernelError("no C compiler found for the monitor kernel; install gcc (or set CC)")


def build(destination: Path | None = None) -> Path:
    """Compile the kernel if its cached copy is missing; return the library path."""
    source = b"".join(path.read_bytes() for path in SOURCES)
    compiler = _compiler()
    include = sysconfig.get_paths()["include"]
    if not (Path(include) / "Python.h").exists():
        raise KernelError(
            f"Python headers not found (no {include}/Python.h), needed to build "
            "the monitor kernel; install the Python development package "
            "(e.g. python3.11-dev)"
        )
    flags = (*CFLAGS, f"-I{include}")
    key = hashlib.sha256(source + " ".join((compiler, *flags)).encode()).hexdigest()[:16]
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    target = destination or cache_dir() / f"{MODULE}_{key}{suffix}"
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        partial = Path(tmp) / target.name
        command = [compiler, *flags, str(SOURCES[0]), "-o", str(partial), "-lm"]
        log.info("compiling the monitor kernel: %s", " ".join(command))
        result = subprocess.run(command, capture_output=True, text=True)
        if result.returncode != 0:
            raise KernelError(f"compiling {SOURCES[0]} failed ({' '.join(command)}):\n{result.stderr}")
        os.replace(partial, target)
    return target


@lru_cache(maxsize=1)
def library() -> ModuleType:
    """The loaded extension: ``update``, ``step`` and ``since_trace``."""
    path = build()
    try:
        loader = importlib.machinery.ExtensionFileLoader(MODULE, str(path))
        spec = importlib.util.spec_from_file_location(MODULE, path, loader=loader)
        module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
        loader.exec_module(module)
    except (ImportError, OSError) as error:
        raise KernelError(f"cannot load the monitor kernel {path}: {error}; delete it to rebuild") from error
    return module
