"""Derived signals: names a spec may use that are computed from measured signals each step.

The safe distances ``d_f_safe`` and ``d_b_safe`` are the motivating case: the monitor
receives speeds from the co-simulation and evaluates the (CasADi-derived) expressions
before the robustness update. The contract is deliberately small so that any fast
evaluator fits: a plain numpy expression, CasADi-generated C behind ctypes, or a
lambda for tests.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from pomsrl.monitor.syntax import Expr

SignalFunction = Callable[..., "np.ndarray | float"]


@dataclass(frozen=True)
class DerivedSignal:
    """A named signal computed from other signals at every sample.

    :param name: the name the spec uses, e.g. ``"d_f_safe"``.
    :param inputs: names of the signals the function reads, in argument order.
    :param function: called as ``function(*values)`` with one value per input; must
        broadcast like numpy (floats for one sample, arrays for a trace or a batch of
        monitors) and return a value of the broadcast shape.
    :param description: one line for ``pomsrl spec check`` and the docs.
    """

    name: str
    inputs: tuple[str, ...]
    function: SignalFunction
    description: str = ""


@dataclass(frozen=True)
class ExpressionSignal:
    """A derived signal given as pSTL arithmetic text, e.g. ``d_f_safe = 1.0*v + v^2/16``.

    The monitors substitute the expression into the spec, so it runs inside the compiled
    kernel at no extra cost per step and rounds exactly like the offline evaluation.
    :meth:`as_derived` gives the same computation in the :class:`DerivedSignal` contract.
    """

    name: str
    expression: Expr
    text: str = ""

    @property
    def inputs(self) -> tuple[str, ...]:
        from pomsrl.monitor.syntax import Signal, walk

        names = dict.fromkeys(n.name for n in walk(self.expression) if isinstance(n, Signal))
        return tuple(names)

    def as_derived(self) -> DerivedSignal:
        """This expression as a numpy-broadcasting function of its inputs.

        The function is generated Python source (one expression, no interpretation per
        call); inputs become ``np.float64`` so a division by zero gives inf as in the
        kernel instead of raising, and arrays broadcast as numpy does.
        """
        arguments = [f"_{i}" for i in range(len(self.inputs))]
        names = dict(zip(self.inputs, arguments))
        source = (
            f"def _derived({', '.join(arguments)}):\n"
            + "".join(f"    {a} = _f64({a})\n" for a in arguments)
            + f"    return {_python(self.expression, names)}\n"
        )
        namespace: dict = {"_f64": np.float64}
        exec(compile(source, f"<derived {self.name}>", "exec"), namespace)  # noqa: S102
        return DerivedSignal(self.name, self.inputs, namespace["_derived"], self.text)


def _python(node: Expr, names: dict[str, str]) -> str:
    """Python source of ``node`` with the same operation order as the kernel's lowering."""
    from pomsrl.monitor import syntax as s

    if isinstance(node, s.Number):
        return f"_f64({node.value!r})"
    if isinstance(node, s.Signal):
        return names[node.name]
    if isinstance(node, s.Negate):
        return f"(-{_python(node.operand, names)})"
    if isinstance(node, s.Power):
        if node.exponent == 0:
            return "_f64(1.0)"
        base = _python(node.base, names)
        product = base
        for _ in range(abs(node.exponent) - 1):
            product = f"({product} * {base})"
        return f"(_f64(1.0) / {product})" if node.exponent < 0 else product
    if isinstance(node, s.Arithmetic):
        return f"({_python(node.left, names)} {node.op} {_python(node.right, names)})"
    raise TypeError(f"not an arithmetic expression: {node!r}")


def expression_signal(text: str, *, signals: Iterable[str] | None = None) -> ExpressionSignal:
    """Parse ``"name = expression"`` (one definition) into an :class:`ExpressionSignal`.

    :param signals: if given, the names the expression may read.
    """
    from pomsrl.monitor.errors import SpecError
    from pomsrl.monitor.parser import parse_expression

    name, equals, body = text.partition("=")
    if not equals or not name.strip().isidentifier() or body.startswith("="):
        raise SpecError(
            "a derived signal is written 'name = expression'",
            text,
            0,
            len(text),
            hint="e.g. 'd_f_safe = 1.0*v + v^2/16'",
        )
    offset = len(name) + 1
    try:
        expression = parse_expression(" " * offset + body, signals)
    except SpecError as error:  # re-anchor the caret in the full definition
        raise SpecError(error.message, text, error.start, error.end, error.hint) from None
    return ExpressionSignal(name.strip(), expression, text)


def as_derived(signal: DerivedSignal | ExpressionSignal) -> DerivedSignal:
    """Either kind in the :class:`DerivedSignal` contract (what a monitor service runs and reports)."""
    return signal.as_derived() if isinstance(signal, ExpressionSignal) else signal
