"""Atomic checkpoints that cannot run code, and the compatibility check on loading.

A checkpoint is one ``torch.save`` file written to a temporary name in the run folder, flushed
to disk and renamed over ``checkpoint.pt``: a kill at any moment leaves either the previous or
the new checkpoint, never a torn one.

Loading never runs code from the file: it is read with ``torch.load(weights_only=True)``, whose
unpickler builds tensors and plain containers (dict, list, tuple, str, numbers, None) only and
refuses any other object. Run folders get shared, and a pickle may name any callable. numpy
arrays and scalars (replay storage, random generator states) are therefore saved as tensors
marked ``{"__numpy__": tensor}`` and turned back on load (:func:`to_plain`, :func:`from_plain`).
"""

from __future__ import annotations

import os
import pickle
import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pomsrl.agents.errors import CheckpointError

FORMAT = 2
CHECKPOINT_NAME = "checkpoint.pt"
"""The full state of a run, for resuming it."""
BEST_NAME = "best.pt"
"""The policy that scored best on the validation seeds (actor weights and that evaluation)."""


def save_checkpoint(run_dir: Path, payload: dict[str, Any], name: str = CHECKPOINT_NAME) -> Path:
    """Write ``payload`` to ``run_dir/name`` atomically; returns the path."""
    path = run_dir / name
    descriptor, temporary = tempfile.mkstemp(prefix=".checkpoint-", suffix=".tmp", dir=run_dir)
    try:
        with os.fdopen(descriptor, "wb") as handle:
            torch.save(to_plain({"format": FORMAT, **payload}), handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    directory = os.open(run_dir, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)
    return path


def load_checkpoint(run_dir: Path, name: str = CHECKPOINT_NAME) -> dict[str, Any]:
    """Read ``run_dir/name``, refusing missing, corrupt or foreign-format files."""
    path = run_dir / name
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}: the run wrote none yet (or the folder is wrong)")
    try:
        payload = from_plain(torch.load(path, weights_only=True))
    except pickle.UnpicklingError as error:
        named = _GLOBAL.search(str(error))
        if named is None:
            raise CheckpointError(f"checkpoint {path} cannot be read (not a torch file); it is corrupt") from None
        raise CheckpointError(
            f"checkpoint {path} was refused: it asks to build objects other than tensors and plain data "
            f"(it names {named.group(1)}). pomsrl never writes such a file; nothing of it was run. "
            "Do not use checkpoints of unknown origin."
        ) from None
    except Exception as error:  # torch raises several unrelated types for a bad file
        raise CheckpointError(f"checkpoint {path} cannot be read ({error}); it is corrupt") from error
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f"checkpoint {path} has format {found!r}, this version reads format {FORMAT}")
    return payload


_NUMPY = "__numpy__"
_GLOBAL = re.compile(r"GLOBAL (\S+)")
"""How torch's weights-only unpickler names the callable a file asked for."""


def to_plain(value: Any) -> Any:
    """``value`` with every numpy array and scalar as a marked tensor (loadable with weights_only)."""
    if isinstance(value, np.ndarray):
        return {_NUMPY: torch.from_numpy(np.ascontiguousarray(value))}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {key: to_plain(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(to_plain(item) for item in value)
    return value


def from_plain(value: Any) -> Any:
    """The inverse of :func:`to_plain`."""
    if isinstance(value, dict):
        if set(value) == {_NUMPY}:
            return value[_NUMPY].numpy()
        return type(value)((key, from_plain(item)) for key, item in value.items())
    if isinstance(value, list | tuple):
        return type(value)(from_plain(item) for item in value)
    return value


def check_compatible(path: Path, saved: dict[str, Any], current: dict[str, Any]) -> None:
    """Refuse a checkpoint whose shapes/algorithm differ from the run that wants to load it."""
    problems = [
        f"{key}: checkpoint has {saved.get(key)!r}, this run {value!r}"
        for key, value in current.items()
        if saved.get(key) != value
    ]
    if problems:
        raise CheckpointError(
            f"checkpoint {path} is incompatible with this run: "
            + "; ".join(problems)
            + ". Resume with the config the run was started with, or start a new run folder."
        )
