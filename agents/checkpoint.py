"""Atomic checkpoints that cannot run code, and the compatibility check on loading.

A checkpoint is one ``torch.save`` file written to a temporary name in the run folder, flushed
to disk and renamed over ``checkpoint.pt``: a kill at any moment leaves either the previous or
the new checkpoint, never a torn one.

Loading never runs code from the file: it is read with ``torch.load(weights_only=True)``, whose
unpickler builds tensors and plain containers (dict, list, tuple, str, numbers, None) only and
refuses any other object. Run folders get shared, and a pickle may name any callable. numpy
arrays and scalars (replay storage, random generator states) are therefore saved as tensors
marked ``{"__numpy__": tensor}`` and turned back on load (:func:`to_plain`, :func:`from_plain`).

Loading never trusts bytes it cannot check either: torch reads the zip records without their
CRCs, so a flipped bit in a tensor would load as another number and a resumed run would differ
without a word. Each file therefore carries ``sha256``, a digest of its whole content (every key,
type, shape and tensor byte, :func:`content_digest`), computed before writing and compared after
reading; a file whose digest differs is refused, naming it. The pack's pending checkpoints and
its manifest are written and read here too, so its two-phase commit is checked the same way.
Files of format 2 (before the digest; the shipped policies) are read unchecked.

A checkpoint's permissions follow the umask, as every other file of a run folder does.
"""

from __future__ import annotations

import hashlib
import logging
import os
import pickle
import re
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pomsrl.agents.errors import CheckpointError

log = logging.getLogger(__name__)

FORMAT = 3
"""Format 3 carries the content digest; format 2 (without it) is still read."""
UNCHECKED_FORMATS = (2,)
DIGEST = "sha256"
"""The key of a checkpoint's content digest."""
CHECKPOINT_NAME = "checkpoint.pt"
"""The full state of a run, for resuming it."""
BEST_NAME = "best.pt"
"""The policy that scored best on the validation seeds (actor weights and that evaluation)."""


def save_checkpoint(run_dir: Path, payload: dict[str, Any], name: str = CHECKPOINT_NAME) -> Path:
    """Write ``payload`` to ``run_dir/name`` atomically, with its content digest; returns the path.

    A write that fails (a full disk, a file size limit) leaves the previous file in place and
    raises :class:`CheckpointError` saying so.
    """
    path = run_dir / name
    plain = to_plain({"format": FORMAT, **payload})
    plain[DIGEST] = content_digest(plain)
    descriptor, temporary = tempfile.mkstemp(prefix=".checkpoint-", suffix=".tmp", dir=run_dir)
    try:
        os.fchmod(descriptor, 0o666 & ~_umask())  # mkstemp makes it 0600; a run folder's files follow the umask
        with os.fdopen(descriptor, "wb") as handle:
            torch.save(plain, handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except (OSError, RuntimeError) as error:  # torch reports a failed write as a RuntimeError
        Path(temporary).unlink(missing_ok=True)
        kept = f"the previous {path.name} is kept" if path.exists() else f"no {path.name} was written"
        raise CheckpointError(
            f"cannot write checkpoint {path}: {_reason(error)}; {kept}. Free space on that disk (or raise the "
            "file size limit) and resume the run"
        ) from error
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    directory = os.open(run_dir, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)
    return path


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _reason(error: BaseException) -> str:
    """Why a write failed, in words (torch's RuntimeError hides the errno of its writer)."""
    if isinstance(error, OSError) and error.strerror:
        return error.strerror
    text = str(error).strip().splitlines()
    return f"the file system refused the write ({text[0] if text else type(error).__name__})"


def load_checkpoint(run_dir: Path, name: str = CHECKPOINT_NAME) -> dict[str, Any]:
    """Read ``run_dir/name``, refusing missing, corrupt, altered or foreign-format files."""
    path = run_dir / name
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}: the run wrote none yet (or the folder is wrong)")
    try:
        plain = torch.load(path, weights_only=True)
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
    found = plain.get("format") if isinstance(plain, dict) else type(plain).__name__
    if not isinstance(plain, dict) or (found != FORMAT and found not in UNCHECKED_FORMATS):
        raise CheckpointError(f"checkpoint {path} has format {found!r}, this version reads format {FORMAT}")
    if found == FORMAT:
        recorded = plain.pop(DIGEST, None)
        if recorded != content_digest(plain):
            raise CheckpointError(
                f"checkpoint {path} is corrupt: its content does not match the digest written with it "
                f"({'none recorded' if recorded is None else 'sha256 differs'}), so some of its bytes changed on "
                "disk or in a copy. Nothing of it was used; restore the file from a backup, or start the run again"
            )
    else:
        log.info("%s has format %s, written before checkpoints carried a digest: read unchecked", path, found)
    return from_plain(plain)


def require(path: Path, payload: dict[str, Any], keys: Iterable[str], what: str = "checkpoint") -> None:
    """Refuse ``payload`` (read from ``path``) unless it holds every one of ``keys``."""
    missing = [key for key in keys if key not in payload]
    if missing:
        raise CheckpointError(
            f"{what} {path} lacks {', '.join(map(repr, missing))}: it was not written by this version of pomsrl "
            "(or was edited); resume with the version that wrote it, or start a new run folder"
        )


def content_digest(value: Any) -> str:
    """sha256 of ``value`` (plain data and tensors): every key, type, shape and byte, in order."""
    digest = hashlib.sha256()
    _feed(digest, value)
    return digest.hexdigest()


def _feed(digest: Any, value: Any) -> None:
    if isinstance(value, torch.Tensor):
        flat = value.detach().cpu().contiguous().reshape(-1)
        digest.update(f"T{value.dtype}{tuple(value.shape)}".encode())
        if flat.numel():
            digest.update(flat.view(torch.uint8).numpy().data)
    elif isinstance(value, dict):
        digest.update(f"D{len(value)}".encode())
        for key, item in value.items():
            _feed(digest, key)
            _feed(digest, item)
    elif isinstance(value, list | tuple):
        digest.update(f"{'L' if isinstance(value, list) else 'U'}{len(value)}".encode())
        for item in value:
            _feed(digest, item)
    else:  # str, int, float, bool, None: the repr tells them apart (1 and 1.0 and True differ)
        text = repr(value).encode()
        digest.update(f"{type(value).__name__}{len(text)}:".encode() + text)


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


ABSENT_MEANS: dict[str, Any] = {"learner": "ddpg"}
"""Compatibility keys that checkpoints of earlier versions lack, with the value they had then."""


def check_compatible(path: Path, saved: dict[str, Any], current: dict[str, Any]) -> None:
    """Refuse a checkpoint whose shapes/algorithm/learner differ from the run that wants to load it."""
    saved = {**ABSENT_MEANS, **saved}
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
