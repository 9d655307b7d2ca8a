"""Derived signals: names a spec may use that are computed from measured signals each step.

The safe distances ``d_f_safe`` and ``d_b_safe`` are the motivating case: the monitor
receives speeds from the co-simulation and evaluates the (CasADi-derived) expressions
before the robustness update. The contract is deliberately small so that any fast
evaluator fits: a plain numpy expression, CasADi-generated C behind ctypes, or a
lambda for tests.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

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
