"""Online robustness monitors: one environment (:class:`OnlineMonitor`) or N (:class:`BatchMonitor`).

Both run the formula's lowered program in the C kernel (:mod:`monitor.kernel`); a step is
one call into the C extension whatever the formula, and each temporal operator costs O(1)
amortised per step with state bounded by its window. Results equal :func:`monitor.offline.evaluate` bit
for bit because both execute the same program.

NaN policy: a NaN in a measured or derived signal, or an atom that evaluates to NaN (e.g.
``inf - inf``), raises :class:`~monitor.errors.SignalError` naming the signal or atom and the
step, and leaves the monitor state as it was before the call. A missing signal raises too.
"""

from __future__ import annotations

import ctypes
import functools
import math
import operator
from collections.abc import Iterable, Mapping, Sequence
from typing import NoReturn

import numpy as np

from pomsrl.monitor import kernel
from pomsrl.monitor.errors import SignalError
from pomsrl.monitor.formula import Formula, check_dt
from pomsrl.monitor.printer import to_text
from pomsrl.monitor.program import Program, lower
from pomsrl.monitor.resolve import Derived, Resolved, resolve


def _number_problem(value: object) -> str | None:
    """Why ``value`` cannot be a sample value (a phrase), or None if it can."""
    if isinstance(value, (str, bytes)):
        return f"must be a number, got {value!r}"
    try:
        float(value)  # type: ignore[arg-type]
    except OverflowError:
        return "is beyond the range of doubles (about 1.8e308)"
    except (TypeError, ValueError):
        return f"must be a number, got {value!r}"
    return None


def _missing(signals: Sequence[str], sample: Mapping[str, object]) -> SignalError:
    missing = [n for n in signals if n not in sample]
    return SignalError(f"sample lacks signal(s) {', '.join(map(repr, missing))}; the spec needs {', '.join(signals)}")


def _pointer(array: np.ndarray, kind: type) -> ctypes._Pointer:
    return array.ctypes.data_as(ctypes.POINTER(kind))


class _Kernel:
    """The arrays and C context of ``n`` monitors running one program."""

    def __init__(self, program: Program, n: int) -> None:
        self.program = program
        self.n = n
        self.code = np.ascontiguousarray(program.code)
        self.consts = program.consts
        self.inputs = np.zeros((n, max(1, len(program.inputs))))
        self.slots = np.zeros((n, program.n_slots))
        self.dstate = np.tile(program.dstate_init, (n, 1))
        self.istate = np.tile(program.istate_init, (n, 1))
        self.err = np.zeros(3, dtype=np.int64)
        self.context = kernel.Context(
            n_code=len(self.code),
            n_pre=program.n_pre,
            n_mon=n,
            n_slots=program.n_slots,
            n_inputs=self.inputs.shape[1],
            n_dstate=self.dstate.shape[1],
            n_istate=self.istate.shape[1],
            root=program.root,
            code=_pointer(self.code, ctypes.c_int64),
            consts=_pointer(self.consts, ctypes.c_double),
            inputs=_pointer(self.inputs, ctypes.c_double),
            slots=_pointer(self.slots, ctypes.c_double),
            dstate=_pointer(self.dstate, ctypes.c_double),
            istate=_pointer(self.istate, ctypes.c_int64),
            err=_pointer(self.err, ctypes.c_int64),
        )
        self.library = kernel.library()
        self.address = ctypes.addressof(self.context)

    def step(self) -> float:
        return self.library.step(self.address)

    def reset(self, indices: np.ndarray | slice = slice(None)) -> None:
        self.dstate[indices] = self.program.dstate_init
        self.istate[indices] = self.program.istate_init

    def error(self, steps: np.ndarray, names: Sequence[str], batched: bool) -> SignalError:
        kind, m, index = (int(v) for v in self.err)
        where = f"monitor {m}, " if batched else ""
        if kind == 1:
            return SignalError(
                f"signal {names[index]!r} is NaN at {where}step {int(steps[m])}; "
                "nothing was updated. NaN is refused by policy: fix the source, "
                "or drop or fill the sample before monitoring"
            )
        atom = to_text(self.program.atoms[index])
        return SignalError(
            f"atom {atom} evaluates to NaN at {where}step {int(steps[m])} (e.g. inf - inf or 0/0); nothing was updated"
        )


class _Refusal:
    """The C kernel's error callback: raises the SignalError that explains why it refused a sample.

    It holds the kernel and the signal names, not the monitor: a callback bound to the monitor
    made each monitor a reference cycle (the monitor, its update, the monitor), which only the
    cycle collector frees. The monitor service then ran a full collection for every episode
    state it dropped (~10 ms here), and every other run's step waited for it.
    """

    def __init__(self, kernel: _Kernel, signals: tuple[str, ...]) -> None:
        self.kernel, self.signals = kernel, signals

    def __call__(self, sample: Mapping[str, object]) -> NoReturn:
        if not isinstance(sample, Mapping):
            raise SignalError(
                f"a sample is a mapping of signal name to value (e.g. a dict), got {type(sample).__name__}: "
                f"{sample!r:.80}"
            )
        inputs = self.kernel.program.inputs
        if any(name not in sample for name in inputs):
            raise _missing(self.signals, sample)
        for name in inputs:
            problem = _number_problem(sample[name])
            if problem is not None:
                raise SignalError(f"signal {name!r} {problem}")
        raise self.kernel.error(np.array([self.kernel.context.count]), inputs, batched=False)


class _MonitorBase:
    """What the single and batched monitors share: resolution, lowering, diagnostics."""

    def __init__(self, formula: Formula | str, dt: float, derived: Iterable[Derived], n: int) -> None:
        self.resolved: Resolved = resolve(formula, derived)
        self.dt = check_dt(dt)
        self.program = lower(self.resolved.formula, self.dt)
        self._kernel = _Kernel(self.program, n)
        self._functions = self.resolved.functions
        self._columns = {name: i for i, name in enumerate(self.program.inputs)}

    @property
    def formula(self) -> Formula:
        """The spec as given (before derived signals were inlined)."""
        return self.resolved.original

    @property
    def signals(self) -> tuple[str, ...]:
        """Measured signals every sample must provide (sorted)."""
        return self.resolved.measured

    def _subformula_slots(self) -> dict[str, int]:
        return {to_text(node): self.program.slots[self.resolved.nodes[node]] for node in self.formula.subformulas()}


class OnlineMonitor(_MonitorBase):
    """Incremental robustness of one formula for one environment.

    >>> m = OnlineMonitor("historically[0, 0.2](x > 0)", dt=0.1)
    >>> [m.update({"x": v}) for v in (1.0, 2.0, -1.0, 3.0, 3.0, 3.0)]
    [1.0, 1.0, -1.0, -1.0, -1.0, 3.0]

    :param formula: a :class:`Formula` or spec text.
    :param dt: the sampling step in seconds (bounds must be multiples of it).
    :param derived: :class:`DerivedSignal`/:class:`ExpressionSignal` definitions the spec uses.
    """

    def __init__(self, formula: Formula | str, dt: float, derived: Iterable[Derived] = ()) -> None:
        super().__init__(formula, dt, derived, 1)
        self._context = self._kernel.context
        self._context.last = math.nan
        self._refuse = _Refusal(self._kernel, self.signals)
        self._step_kernel = functools.partial(
            self._kernel.library.update, self._kernel.address, self.program.inputs, self._refuse
        )
        # (name, function, getter of its inputs, one input?): itemgetter instead of a
        # generator of lookups, which costs ~1 us per call here.
        self._plan = [(f.name, f.function, operator.itemgetter(*f.inputs), len(f.inputs) == 1) for f in self._functions]
        if not self._functions:
            # Fast path: the C function itself reads the sample dict, steps and counts, so a
            # call costs one C call instead of a Python frame around it (~40 % of the step).
            self.update = self._step_kernel  # type: ignore[method-assign]

    def reset(self) -> None:
        """Forget every past sample (start of a new episode)."""
        self._kernel.reset()
        self._context.count = 0
        self._context.last = math.nan

    @property
    def step(self) -> int:
        """Samples seen since the last reset."""
        return self._context.count

    @property
    def robustness(self) -> float:
        """Robustness of the last update (NaN before the first)."""
        return self._context.last

    @property
    def verdict(self) -> bool:
        """Satisfied at the last update: robustness >= 0 (the paper's convention; see docs)."""
        return self.robustness >= 0

    def update(self, sample: Mapping[str, float]) -> float:
        """Take one sample (signal name -> value) and return the robustness now.

        Without opaque derived functions this method is replaced per instance by the C
        kernel's update, which behaves identically (same results, same errors).
        """
        if not isinstance(sample, Mapping):
            return self._refuse(sample)
        values: dict[str, float | np.ndarray] = dict(sample)
        try:
            for name, function, get, single in self._plan:
                values[name] = function(get(values)) if single else function(*get(values))
        except (KeyError, TypeError, ValueError, OverflowError):
            return self._refuse(sample)
        return self._step_kernel(values)

    def subformulas(self) -> dict[str, float]:
        """Current robustness of every subformula, keyed by its canonical text."""
        row = self._kernel.slots[0]
        return {text: float(row[slot]) for text, slot in self._subformula_slots().items()}


class BatchMonitor(_MonitorBase):
    """``n`` independent online monitors of one formula, stepped together in one C call.

    For vectorised environments: column arrays in, an ``(n,)`` robustness array out;
    :meth:`reset` takes the indices of the environments that start a new episode.
    """

    def __init__(self, formula: Formula | str, dt: float, n: int, derived: Iterable[Derived] = ()) -> None:
        if not (isinstance(n, int) and n >= 1):
            raise SignalError(f"a batch needs n >= 1 monitors, got {n!r}")
        super().__init__(formula, dt, derived, n)
        self.n = n
        self._steps = np.zeros(n, dtype=np.int64)
        self.robustness = np.full(n, np.nan)
        # update_array's columns are self.signals; map them onto the kernel's input columns
        self._order = [self._columns.get(name, -1) for name in self.signals]
        self._identity = self._order == list(range(self._kernel.inputs.shape[1]))

    def reset(self, indices: Sequence[int] | np.ndarray | None = None) -> None:
        """Reset all monitors, or only those at ``indices`` (integers in [0, n))."""
        chosen = slice(None) if indices is None else self._indices(indices)
        self._kernel.reset(chosen)
        self._steps[chosen] = 0
        self.robustness[chosen] = np.nan

    def _indices(self, indices: Sequence[int] | np.ndarray) -> np.ndarray:
        array = np.asarray(indices)
        if array.dtype == bool and array.shape == (self.n,):
            return np.flatnonzero(array)
        if array.ndim > 1 or (array.size and not np.issubdtype(array.dtype, np.integer)):
            raise SignalError(f"reset takes indices of monitors (integers in [0, {self.n})), got {indices!r}")
        outside = array[(array < 0) | (array >= self.n)]
        if outside.size:
            raise SignalError(
                f"reset: monitor index {int(outside[0])} does not exist; this batch has {self.n} (0..{self.n - 1})"
            )
        return array.astype(np.int64)

    @property
    def verdict(self) -> np.ndarray:
        """Boolean array: robustness >= 0 at the last update."""
        return self.robustness >= 0

    def update(self, samples: Mapping[str, np.ndarray]) -> np.ndarray:
        """Take one sample per monitor (name -> array of shape ``(n,)``); return robustness."""
        if not isinstance(samples, Mapping):
            raise SignalError(f"samples are a mapping of signal name to array, got {type(samples).__name__}")
        try:
            values: dict[str, np.ndarray | float] = {name: samples[name] for name in self.signals}
        except KeyError:
            raise _missing(self.signals, samples) from None
        for function in self._functions:
            values[function.name] = function.function(*(values[n] for n in function.inputs))
        inputs = self._kernel.inputs
        for name, column in self._columns.items():
            try:
                inputs[:, column] = values[name]
            except (ValueError, TypeError, OverflowError) as error:
                raise SignalError(
                    f"signal {name!r} must be a number or an array of shape ({self.n},): {error}"
                ) from None
        return self._run()

    def update_array(self, values: np.ndarray) -> np.ndarray:
        """Fast path: ``values[m, j]`` is measured signal ``self.signals[j]`` of monitor m.

        Only for specs without opaque derived functions (the columns are the kernel's).
        """
        if self._functions:
            raise SignalError("update_array needs a spec without DerivedSignal functions; use update(samples)")
        if np.shape(values) != (self.n, len(self.signals)):
            raise SignalError(
                f"update_array takes shape ({self.n}, {len(self.signals)}) for "
                f"signals {', '.join(self.signals)}; got {np.shape(values)}"
            )
        if self._identity:
            self._kernel.inputs[:] = values
        else:
            self._kernel.inputs[:, self._order] = values
        return self._run()

    def _run(self) -> np.ndarray:
        value = self._kernel.step()
        if value != value:
            raise self._kernel.error(self._steps, self.program.inputs, batched=True)
        self._steps += 1
        self.robustness = self._kernel.slots[:, self.program.root].copy()
        return self.robustness

    def subformulas(self) -> dict[str, np.ndarray]:
        """Current robustness of every subformula for every monitor."""
        slots = self._kernel.slots
        return {text: slots[:, slot].copy() for text, slot in self._subformula_slots().items()}
