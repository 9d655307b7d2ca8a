"""Offline robustness of a whole recorded trace, vectorised with numpy.

Executes the same lowered program as the online kernel (see :mod:`monitor.program`), one
instruction per array operation: arithmetic and min/max elementwise, windows with
:func:`monitor.windows.sliding`, unbounded windows with ``accumulate``. ``since`` is the
one operator whose candidate set cannot be written as array operations; it runs in the
kernel's C loop over the arrays (O(1) amortised per sample, like online).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from pomsrl.monitor import kernel
from pomsrl.monitor import program as p
from pomsrl.monitor.errors import SignalError
from pomsrl.monitor.formula import Formula
from pomsrl.monitor.printer import to_text
from pomsrl.monitor.resolve import Derived, Resolved, resolve
from pomsrl.monitor.windows import delay, sliding


def _columns(trace: Mapping[str, np.ndarray], names: Iterable[str]) -> dict[str, np.ndarray]:
    columns: dict[str, np.ndarray] = {}
    missing = [n for n in names if n not in trace]
    if missing:
        raise SignalError(
            f"trace lacks signal(s) {', '.join(map(repr, missing))}; it has "
            f"{', '.join(map(repr, sorted(trace))) or 'none'}"
        )
    lengths = set()
    for name in names:
        try:
            column = np.asarray(trace[name], dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise SignalError(f"signal {name!r} is not numeric: {error}") from None
        if column.ndim != 1:
            raise SignalError(f"signal {name!r} must be 1-D, got shape {column.shape}")
        lengths.add(len(column))
        columns[name] = column
    if len(lengths) > 1:
        shapes = ", ".join(f"{n}: {len(c)}" for n, c in columns.items())
        raise SignalError(f"signals have different lengths ({shapes})")
    return columns


def _nan_error(what: str, column: np.ndarray, dt: float) -> SignalError:
    k = int(np.flatnonzero(np.isnan(column))[0])
    return SignalError(
        f"{what} is NaN at sample {k} (t = {k * dt:g} s); NaN is refused by "
        "policy: fix the trace or cut it before that sample"
    )


def evaluate_program(program: p.Program, columns: Mapping[str, np.ndarray], dt: float, n: int) -> list[np.ndarray]:
    """Every slot of ``program`` as an array over the ``n`` samples."""
    slots: list[np.ndarray] = [np.empty(0)] * program.n_slots
    with np.errstate(all="ignore"):
        for op, dst, x, y, param, doff, _ in program.code.tolist():
            if op == p.CONST:
                slots[dst] = np.full(n, program.consts[param])
            elif op == p.LOAD:
                slots[dst] = columns[program.inputs[param]]
                if np.isnan(slots[dst]).any():
                    raise _nan_error(f"signal {program.inputs[param]!r}", slots[dst], dt)
            elif op in _ELEMENTWISE:
                slots[dst] = _ELEMENTWISE[op](slots[x], slots[y])
            elif op == p.NEG:
                slots[dst] = -slots[x]
            elif op == p.CHECK:
                if np.isnan(slots[x]).any():
                    raise _nan_error(f"atom {to_text(program.atoms[param])}", slots[x], dt)
            elif op == p.DELAY:
                # The online ring starts full of the fill value (-inf, or +inf for windows of min).
                slots[dst] = delay(slots[x], param, float(program.dstate_init[doff]))
            elif op in (p.ONCE_W, p.HIST_W):
                slots[dst] = sliding(slots[x], param, np.maximum if op == p.ONCE_W else np.minimum)
            elif op in (p.ONCE_U, p.HIST_U):
                slots[dst] = (np.maximum if op == p.ONCE_U else np.minimum).accumulate(slots[x])
            elif op in (p.SINCE_W, p.SINCE_U):
                slots[dst] = _since(slots[x], slots[y], param if op == p.SINCE_W else 0)
    return slots


_ELEMENTWISE = {
    p.ADD: np.add,
    p.SUB: np.subtract,
    p.MUL: np.multiply,
    p.DIV: np.divide,
    p.MIN: np.minimum,
    p.MAX: np.maximum,
}


def _since(phi: np.ndarray, psi: np.ndarray, width: int) -> np.ndarray:
    phi, psi = np.ascontiguousarray(phi), np.ascontiguousarray(psi)
    out = np.empty(len(phi))
    kernel.library().since_trace(phi.ctypes.data, psi.ctypes.data, len(phi), width, out.ctypes.data)
    return out


def evaluate(
    formula: Formula | str, trace: Mapping[str, np.ndarray], dt: float, derived: Iterable[Derived] = ()
) -> np.ndarray:
    """Robustness of ``formula`` at every sample of ``trace`` (name -> 1-D array).

    Equal, float for float, to feeding the samples one by one to an :class:`OnlineMonitor`.
    NaN anywhere in a used signal raises :class:`SignalError` with the first bad sample.
    """
    resolved, program, slots = evaluate_all(formula, trace, dt, derived)
    return slots[program.root].copy()


def evaluate_all(
    formula: Formula | str, trace: Mapping[str, np.ndarray], dt: float, derived: Iterable[Derived] = ()
) -> tuple[Resolved, p.Program, list[np.ndarray]]:
    """What :func:`evaluate` computes, every slot kept: the robustness of subformula ``f`` of
    ``formula`` (as given) is ``slots[program.slots[resolved.nodes[f]]]``.

    A derived signal named like a signal of the trace is refused: it would replace the measured
    values without a word."""
    derived = tuple(derived)
    shadowed = sorted(d.name for d in derived if d.name in trace)
    if shadowed:
        raise SignalError(
            f"derived signal(s) {', '.join(map(repr, shadowed))} have the name of a signal the trace measures; a "
            f"derived signal cannot replace a measured one: give it another name (e.g. {shadowed[0]}_derived)"
        )
    resolved = resolve(formula, derived)
    program = p.lower(resolved.formula, dt)
    columns = _columns(trace, resolved.measured)
    n = len(next(iter(columns.values()))) if columns else _length(trace)
    for function in resolved.functions:
        with np.errstate(all="ignore"):
            value = function.function(*(columns[name] for name in function.inputs))
        columns[function.name] = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,))
    return resolved, program, evaluate_program(program, columns, dt, n)


def _length(trace: Mapping[str, np.ndarray]) -> int:
    """Sample count of a trace whose spec reads no signal (constant atoms only)."""
    lengths = {len(np.asarray(v)) for v in trace.values()}
    if len(lengths) != 1:
        raise SignalError(
            "cannot tell the trace length: the spec reads no signal and the trace has no columns of one length"
        )
    return lengths.pop()
