"""The pomsrl wire format: small binary messages, one per Zenoh sample.

Every message starts with the same 12-byte header (little-endian)::

    offset  size  field
    0       2     magic   b"PS"
    2       1     version PROTOCOL_VERSION
    3       1     kind    a Kind value
    4       4     episode uint32, chosen by the agent at reset
    8       4     step    uint32, k of the step the message belongs to (0 = the reset state)

followed by a body whose layout depends on the kind (docs/protocol.md has the full table,
enough to write a compatible monitor or simulator in another language). A reply is matched
to its request by (episode, step), never by arrival order. Floats are IEEE-754 binary64, so
values cross the process boundary bit for bit (the in-process and distributed runs are
identical). A step of the default scenario costs 30 bytes (ACTION) + 111 (STEP) + 20
(ROBUSTNESS); the STEP as JSON is 169 bytes and 1.7x slower to encode and decode
(benchmarks/zenoh_step.py). BATCH_* messages carry many environments of one worker at once.
"""

from __future__ import annotations

import enum
import functools
import json
import math
import re
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pomsrl.transport.errors import ProtocolError

PROTOCOL_VERSION = 1
MAGIC = b"PS"
HEADER = struct.Struct("<2sBBII")
_COUNT = struct.Struct("<H")
_DOUBLE = struct.Struct("<d")
_RESET = struct.Struct("<Bq")
_STEP = struct.Struct("<dBH")
_START = struct.Struct("<dH")
_SOURCE = struct.Struct("<B")
_BUSY = struct.Struct("<dd")
MAX_VALUES = 4096
"""Upper bound of a value array; a larger count is refused as corrupt."""
MAX_OVERRIDES = 256
"""Upper bound of the start-value overrides of one RESET."""
_MAX_NAME = 256
MAX_JSON_BYTES = 256 * 1024
"""Upper bound of the JSON part of a message (RESET overrides, start metadata): 256 overrides
or 4096 signal names of about 60 characters fit."""
MAX_JSON_DEPTH = 8
"""Deepest nesting of arrays and objects a JSON part may have (the protocol's need 2). Checked
before parsing: Python's parser recurses, and 5 000 nested arrays raised RecursionError."""


class Kind(enum.IntEnum):
    """Message kinds (byte 3 of the header)."""

    RESET = 1
    ACTION = 2
    EPISODE_START = 3
    STEP = 4
    ROBUSTNESS = 5
    ERROR = 6
    BATCH_RESET = 7
    BATCH_ACTION = 8
    BATCH_STEP = 9
    BATCH_ROBUSTNESS = 10
    BUSY = 11


CRASH_REPORT_PREFIX = "the cosim process died"
"""How an ERROR from the cosim supervisor starts: the cosim process was killed, e.g. by an FMU crash."""
FROZEN_REPORT_PREFIX = "the cosim process froze"
"""How the supervisor's ERROR starts when its child was stopped (it is killed then)."""
SUPERVISOR_FROZEN_PREFIX = "the cosim supervisor froze"
"""How the cosim child's ERROR starts when it found its supervisor stopped (it stops then)."""
SUPERVISOR_REPORTS = (CRASH_REPORT_PREFIX, FROZEN_REPORT_PREFIX, SUPERVISOR_FROZEN_PREFIX)
"""Every ERROR that starts with one of these means: the cosim of the worker is gone."""


class Source(enum.IntEnum):
    """Which kind of process sent an ERROR."""

    COSIM = 1
    MONITOR = 2
    AGENT = 3


class Status(enum.IntEnum):
    """State of the episode after a STEP."""

    RUNNING = 0
    TERMINATED = 1
    """A termination condition fired; the text is its name."""
    TRUNCATED = 2
    """The scenario's stop time was reached."""
    FAILED = 3
    """An FMU failed; no signals, the text is a JSON object {instance, time, message}."""


@dataclass(frozen=True, slots=True)
class Reset:
    """agent -> cosim: start episode ``episode`` (its step is 0)."""

    episode: int
    seed: int | None
    overrides: Mapping[str, float | int | bool] = field(default_factory=dict)
    """Start values ``{"instance.variable": value}``: decode admits at most MAX_OVERRIDES finite
    numbers or booleans; the cosim checks each against its variable's type and min/max."""
    step: int = 0


@dataclass(frozen=True, slots=True)
class Action:
    """agent -> cosim: apply ``values`` (physical units, scenario order) to go from step-1 to step."""

    episode: int
    step: int
    values: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class EpisodeStart:
    """cosim -> monitor, agent: the initial signals of an episode, with their names."""

    episode: int
    time: float
    signals: tuple[float, ...]
    signal_names: tuple[str, ...]
    dt: float
    steps: int
    step: int = 0


@dataclass(frozen=True, slots=True)
class StepResult:
    """cosim -> monitor, agent: the signals after step ``step``."""

    episode: int
    step: int
    time: float
    status: Status
    signals: tuple[float, ...]
    text: str = ""


@dataclass(frozen=True, slots=True)
class Robustness:
    """monitor -> agent: rho(Phi, step) of the episode."""

    episode: int
    step: int
    rho: float


@dataclass(frozen=True, slots=True)
class Error:
    """any -> the sender's error key: a message was dropped; ``text`` says where and why."""

    episode: int
    step: int
    source: Source
    text: str


@dataclass(frozen=True, slots=True)
class Busy:
    """cosim supervisor -> the agent's error key: the request (episode, step) is still being
    served, one FMI call has lasted ``elapsed_s`` (the supervisor kills the FMU process at
    ``limit_s``); ``text`` names the instance and its FMU. Not an error: the agent keeps waiting."""

    episode: int
    step: int
    elapsed_s: float
    limit_s: float
    text: str


@dataclass(frozen=True, slots=True, eq=False)
class BatchReset:
    """agent -> cosim: start an episode in each of ``len(seeds)`` environments of the worker."""

    episode: int
    seeds: tuple[int, ...]
    step: int = 0


@dataclass(frozen=True, slots=True, eq=False)
class BatchAction:
    """agent -> cosim: ``actions[i]`` for environment i (shape ``(n_envs, n_actions)``)."""

    episode: int
    step: int
    actions: np.ndarray


@dataclass(frozen=True, slots=True, eq=False)
class BatchStep:
    """cosim -> monitor, agent: per environment a Status and its signals (``(n_envs, n_signals)``).

    At step 0 (the answer to BATCH_RESET) ``metadata`` carries the signal names, dt and steps.
    An environment whose episode ended keeps its status and last signals until the next reset.
    """

    episode: int
    step: int
    status: np.ndarray
    signals: np.ndarray
    metadata: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True, eq=False)
class BatchRobustness:
    """monitor -> agent: rho of every environment (NaN where its episode already ended)."""

    episode: int
    step: int
    rho: np.ndarray


Message = (
    Reset
    | Action
    | EpisodeStart
    | StepResult
    | Robustness
    | Error
    | BatchReset
    | BatchAction
    | BatchStep
    | BatchRobustness
    | Busy
)
BATCH_MAX = 4096
"""Upper bound of environments per batch message."""
_SHAPE = struct.Struct("<HH")


def _header(kind: Kind, episode: int, step: int) -> bytes:
    return HEADER.pack(MAGIC, PROTOCOL_VERSION, kind, episode, step)


def _values(values: Sequence[float]) -> bytes:
    return _COUNT.pack(len(values)) + struct.pack(f"<{len(values)}d", *values)


def encode(message: Message) -> bytes:
    """The bytes of ``message`` (see the module docstring and docs/protocol.md)."""
    if isinstance(message, Action):
        return _header(Kind.ACTION, message.episode, message.step) + _values(message.values)
    if isinstance(message, StepResult):
        n = len(message.signals)
        return (
            _header(Kind.STEP, message.episode, message.step)
            + _STEP.pack(message.time, message.status, n)
            + struct.pack(f"<{n}d", *message.signals)
            + message.text.encode()
        )
    if isinstance(message, Robustness):
        return _header(Kind.ROBUSTNESS, message.episode, message.step) + _DOUBLE.pack(message.rho)
    if isinstance(message, Reset):
        has_seed = message.seed is not None
        body = _RESET.pack(1 if has_seed else 0, message.seed if has_seed else 0)
        text = json.dumps(dict(message.overrides), separators=(",", ":")) if message.overrides else ""
        return _header(Kind.RESET, message.episode, 0) + body + text.encode()
    if isinstance(message, EpisodeStart):
        n = len(message.signals)
        meta = json.dumps(
            {"signals": list(message.signal_names), "dt": message.dt, "steps": message.steps}, separators=(",", ":")
        )
        return (
            _header(Kind.EPISODE_START, message.episode, 0)
            + _START.pack(message.time, n)
            + struct.pack(f"<{n}d", *message.signals)
            + meta.encode()
        )
    if isinstance(message, Error):
        return _header(Kind.ERROR, message.episode, message.step) + _SOURCE.pack(message.source) + message.text.encode()
    if isinstance(message, BatchAction):
        n, m = message.actions.shape
        return (
            _header(Kind.BATCH_ACTION, message.episode, message.step)
            + _SHAPE.pack(n, m)
            + np.ascontiguousarray(message.actions, dtype="<f8").tobytes()
        )
    if isinstance(message, BatchStep):
        n, m = message.signals.shape
        metadata = json.dumps(dict(message.metadata), separators=(",", ":")).encode() if message.metadata else b""
        return (
            _header(Kind.BATCH_STEP, message.episode, message.step)
            + _SHAPE.pack(n, m)
            + np.ascontiguousarray(message.status, dtype="u1").tobytes()
            + np.ascontiguousarray(message.signals, dtype="<f8").tobytes()
            + metadata
        )
    if isinstance(message, BatchRobustness):
        return (
            _header(Kind.BATCH_ROBUSTNESS, message.episode, message.step)
            + _COUNT.pack(len(message.rho))
            + np.ascontiguousarray(message.rho, dtype="<f8").tobytes()
        )
    if isinstance(message, Busy):
        return (
            _header(Kind.BUSY, message.episode, message.step)
            + _BUSY.pack(message.elapsed_s, message.limit_s)
            + message.text.encode()
        )
    if isinstance(message, BatchReset):
        return (
            _header(Kind.BATCH_RESET, message.episode, 0)
            + _COUNT.pack(len(message.seeds))
            + struct.pack(f"<{len(message.seeds)}q", *message.seeds)
        )
    raise TypeError(f"not a protocol message: {message!r}")


def peek(data: bytes) -> tuple[Kind, int, int]:
    """Check the header and return (kind, episode, step) without decoding the body."""
    if len(data) < HEADER.size:
        raise ProtocolError(f"truncated message: {len(data)} bytes, the header alone has {HEADER.size}")
    magic, version, kind, episode, step = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ProtocolError(f"byte 0: magic is {magic!r}, expected {MAGIC!r} (not a pomsrl message)")
    if version != PROTOCOL_VERSION:
        raise ProtocolError(
            f"byte 2: protocol version {version}, this process speaks {PROTOCOL_VERSION}; "
            "run the same pomsrl version on every process"
        )
    try:
        return Kind(kind), episode, step
    except ValueError:
        raise ProtocolError(
            f"byte 3: unknown message kind {kind}; known: " + ", ".join(f"{k.value} {k.name}" for k in Kind)
        ) from None


def decode(data: bytes) -> Message:
    """Parse one message; raise :class:`ProtocolError` naming the field and offset on bad input."""
    data = bytes(data)
    kind, episode, step = peek(data)
    reader = _Reader(data, kind)
    if kind is Kind.ACTION:
        message: Message = Action(episode, step, reader.values("actions"))
    elif kind is Kind.STEP:
        time, status, n = reader.unpack(_STEP, "time, status, count")
        try:
            status = Status(status)
        except ValueError:
            raise reader.error(f"unknown status {status}", back=_STEP.size - 8) from None
        message = StepResult(episode, step, time, status, reader.array(n, "signals"), reader.text("text"))
    elif kind is Kind.ROBUSTNESS:
        (rho,) = reader.unpack(_DOUBLE, "rho")
        message = Robustness(episode, step, rho)
    elif kind is Kind.RESET:
        has_seed, seed = reader.unpack(_RESET, "seed")
        text = reader.text("overrides")
        overrides = _overrides(reader, reader.json_object(text, "overrides")) if text else {}
        message = Reset(episode, seed if has_seed else None, overrides, step)
    elif kind is Kind.EPISODE_START:
        time, n = reader.unpack(_START, "time, count")
        signals = reader.array(n, "signals")
        meta = reader.json_object(reader.text("metadata"), "metadata")
        names = meta.get("signals")
        if not isinstance(names, list) or len(names) != n or not all(_is_name(x) for x in names):
            raise reader.error(
                f"metadata 'signals' must list {n} names (printable, at most {_MAX_NAME} characters), "
                f"got {_clip(repr(names))}"
            )
        dt, steps = meta.get("dt"), meta.get("steps")
        if not isinstance(dt, int | float) or not isinstance(steps, int) or abs(dt) > 1e300:
            raise reader.error(f"metadata needs a number 'dt' and an integer 'steps', got {_clip(repr(meta))}")
        message = EpisodeStart(episode, time, signals, tuple(names), float(dt), steps, step)
    elif kind is Kind.BATCH_ACTION:
        n, m = reader.unpack(_SHAPE, "shape")
        message = BatchAction(episode, step, reader.matrix(n, m, "<f8", "actions"))
    elif kind is Kind.BATCH_STEP:
        n, m = reader.unpack(_SHAPE, "shape")
        statuses = reader.matrix(n, 1, "u1", "status").reshape(n)
        if statuses.size and int(statuses.max()) > max(Status):
            raise reader.error(f"unknown status {int(statuses.max())}", back=n)
        matrix = reader.matrix(n, m, "<f8", "signals")
        text = reader.text("metadata")
        message = BatchStep(episode, step, statuses, matrix, reader.json_object(text, "metadata") if text else {})
    elif kind is Kind.BATCH_ROBUSTNESS:
        (n,) = reader.unpack(_COUNT, "count")
        message = BatchRobustness(episode, step, reader.matrix(n, 1, "<f8", "rho").reshape(n))
    elif kind is Kind.BATCH_RESET:
        (n,) = reader.unpack(_COUNT, "count")
        if n > BATCH_MAX:
            raise reader.error(f"seeds: count {n} exceeds {BATCH_MAX}", back=2)
        message = BatchReset(episode, reader.unpack(struct.Struct(f"<{n}q"), f"seeds ({n} int64)"), step)
    elif kind is Kind.BUSY:
        elapsed, limit = reader.unpack(_BUSY, "elapsed, limit")
        message = Busy(episode, step, elapsed, limit, reader.text("text"))
    else:
        (source,) = reader.unpack(_SOURCE, "source")
        try:
            source = Source(source)
        except ValueError:
            raise reader.error(f"unknown source {source}", back=1) from None
        message = Error(episode, step, source, reader.text("text"))
    reader.done()
    return message


def _overrides(reader: _Reader, table: dict[str, Any]) -> dict[str, float | int | bool]:
    """The overrides of a RESET: bounded in number and name length, values finite numbers or booleans."""
    if len(table) > MAX_OVERRIDES:
        raise reader.error(f"overrides: {len(table)} entries, at most {MAX_OVERRIDES}")
    for name, value in table.items():
        if len(name) > _MAX_NAME:
            raise reader.error(f"overrides: a name of {len(name)} characters, at most {_MAX_NAME}")
        if not isinstance(value, int | float) or (isinstance(value, float) and not math.isfinite(value)):
            raise reader.error(
                f"overrides: {_clip(repr(name))} = {_clip(repr(value))} is not a finite number or a boolean "
                "(JSON true/false)"
            )
    return table


@functools.lru_cache(maxsize=64)
def _doubles(n: int) -> struct.Struct:
    """The layout of n doubles (cached: building a Struct costs more than using it)."""
    return struct.Struct(f"<{n}d")


class _Reader:
    """Sequential reader that turns every short read into an error naming field and offset."""

    def __init__(self, data: bytes, kind: Kind) -> None:
        self.data, self.kind, self.offset = data, kind, HEADER.size

    def error(self, what: str, back: int = 0) -> ProtocolError:
        return ProtocolError(f"{self.kind.name} message, byte {self.offset - back}: {what}")

    def unpack(self, layout: struct.Struct, name: str) -> tuple[Any, ...]:
        if len(self.data) - self.offset < layout.size:
            raise self.error(
                f"truncated: field(s) {name} need {layout.size} bytes, {len(self.data) - self.offset} left"
            )
        values = layout.unpack_from(self.data, self.offset)
        self.offset += layout.size
        return values

    def array(self, n: int, name: str) -> tuple[float, ...]:
        if n > MAX_VALUES:
            raise self.error(f"{name}: count {n} exceeds {MAX_VALUES}", back=2)
        return self.unpack(_doubles(n), f"{name} ({n} doubles)")

    def matrix(self, n: int, m: int, dtype: str, name: str) -> np.ndarray:
        if n > BATCH_MAX or m > MAX_VALUES:
            raise self.error(f"{name}: shape ({n}, {m}) exceeds ({BATCH_MAX}, {MAX_VALUES})")
        size = n * m * np.dtype(dtype).itemsize
        if len(self.data) - self.offset < size:
            raise self.error(
                f"truncated: {name} ({n} x {m} {dtype}) need {size} bytes, {len(self.data) - self.offset} left"
            )
        array = np.frombuffer(self.data, dtype=dtype, count=n * m, offset=self.offset).reshape(n, m)
        self.offset += size
        return array

    def values(self, name: str) -> tuple[float, ...]:
        (n,) = self.unpack(_COUNT, f"{name} count")
        return self.array(n, name)

    def text(self, name: str) -> str:
        raw = self.data[self.offset :]
        try:
            text = raw.decode()
        except UnicodeDecodeError as error:
            raise self.error(f"{name} is not UTF-8 ({error.reason} at +{error.start})") from None
        self.offset = len(self.data)
        return text

    def json_object(self, text: str, name: str) -> dict[str, Any]:
        if len(text) > MAX_JSON_BYTES:
            raise self.error(f"{name}: {len(text)} characters of JSON, at most {MAX_JSON_BYTES}")
        if _nested_deeper(text, MAX_JSON_DEPTH):
            raise self.error(f"{name}: JSON nested deeper than {MAX_JSON_DEPTH} arrays or objects")
        try:
            value = json.loads(text)
        except json.JSONDecodeError as error:
            raise self.error(f"{name} is not JSON: {error.msg} at character {error.pos}") from None
        except ValueError as error:  # e.g. an integer of more digits than Python converts
            raise self.error(f"{name} is not usable JSON: {error}") from None
        if not isinstance(value, dict):
            raise self.error(f"{name} must be a JSON object, got {type(value).__name__}")
        return value

    def done(self) -> None:
        if self.offset != len(self.data):
            raise self.error(f"{len(self.data) - self.offset} unexpected trailing byte(s)")


def _is_name(value: object) -> bool:
    return isinstance(value, str) and len(value) <= _MAX_NAME and value.isprintable()


def _clip(text: str, limit: int = 200) -> str:
    """``text`` cut to ``limit`` characters for an error message (a hostile value can be huge)."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


_JSON_SPECIAL = re.compile(r'[\\"\[\]{}]')


def _nested_deeper(text: str, limit: int) -> bool:
    """Whether ``text`` opens more than ``limit`` arrays/objects inside each other (brackets in
    strings do not count); linear in the text, and exact for valid JSON."""
    if text.count("[") + text.count("{") <= limit:
        return False
    depth, in_string, escaped_at = 0, False, -1
    for match in _JSON_SPECIAL.finditer(text):
        at, char = match.start(), match.group()
        if at == escaped_at:
            continue
        if in_string:
            if char == "\\":
                escaped_at = at + 1
            elif char == '"':
                in_string = False
        elif char == '"':
            in_string = True
        elif char in "[{":
            depth += 1
            if depth > limit:
                return True
        elif char in "]}":
            depth -= 1
    return False
