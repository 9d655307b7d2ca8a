"""Atomic checkpoints and the compatibility check on loading.

A checkpoint is one ``torch.save`` file written to a temporary name in the run folder, flushed
to disk and renamed over ``checkpoint.pt``: a kill at any moment leaves either the previous or
the new checkpoint, never a torn one. Files are pickles; load only checkpoints you wrote.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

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
            torch.save({"format": FORMAT, **payload}, handle)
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
        payload = torch.load(path, weights_only=name == BEST_NAME)  # best.pt holds only tensors and plain data
    except Exception as error:  # torch raises several unrelated types for a bad file
        raise CheckpointError(f"checkpoint {path} cannot be read ({error}); it is corrupt") from error
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f"checkpoint {path} has format {found!r}, this version reads format {FORMAT}")
    return payload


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
