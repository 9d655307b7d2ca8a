"""Lower a :class:`~monitor.formula.Formula` to the register program the kernel runs.

Both evaluators execute this one program: the C kernel sample by sample (online) and
:mod:`monitor.offline` array by array, which is why they agree to the last bit. Lowering:

- ``x > y`` -> ``x - y``; ``x < y`` -> ``y - x`` (then a NaN check); ``^n`` -> multiplications;
  ``scale[c](x > y)`` -> ``(x - y) / c``;
- ``not`` -> negation, ``and``/``or`` -> min/max, ``f -> g`` -> ``max(-f, g)``;
- ``once[a,b] f`` -> ``once_w(delay_a(f))`` with ``w = b - a + 1`` steps (``delay`` fills the
  first ``a`` samples with -inf, the empty window); likewise ``historically`` with +inf;
- ``f since[a,b] g`` -> ``min(historically_w=a(f), delay_a(f since[0, b-a] g))``: every
  witness t' <= t-a must also see f hold on (t-a, t], the common last ``a`` samples;
- ``prev f`` -> ``delay_1(f)``.

Equal subtrees share one slot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pomsrl.monitor import syntax as s
from pomsrl.monitor.errors import SpecError
from pomsrl.monitor.formula import Formula, check_dt, to_steps

(CONST, LOAD, ADD, SUB, MUL, DIV, NEG, CHECK, MIN, MAX, DELAY, ONCE_W, HIST_W, ONCE_U, HIST_U, SINCE_W, SINCE_U) = (
    range(17)
)
_ARITHMETIC = {"+": ADD, "-": SUB, "*": MUL, "/": DIV}

MAX_STATE_SAMPLES = 10**6
"""Most past samples one monitor may keep (all windows and delays together, ~16 bytes each:
about 16 MB). Why: a window's state grows as its length over dt, and a tiny dt from the
network (an EPISODE_START with dt = 2e-7 for a 2 s window: 10^7 samples, 300-540 MB) must be
refused before anything is allocated. At dt = 0.1 s this allows windows of 10^5 s."""


@dataclass(frozen=True)
class Program:
    """A lowered formula.

    :param code: ``(n, 7)`` int64 rows ``(op, dst, x, y, p, doff, ioff)``.
    :param consts: constants read by CONST.
    :param inputs: signal names read by LOAD, in input-column order.
    :param n_slots: slots per monitor.
    :param n_pre: leading instructions that only read inputs (arithmetic and atoms).
    :param root: slot of the whole formula.
    :param slots: slot of every subformula.
    :param atoms: the atom checked by each CHECK (its ``p``), for error messages.
    :param dstate_init: initial float state of one monitor.
    :param istate_init: initial integer state of one monitor.
    """

    code: np.ndarray
    consts: np.ndarray
    inputs: tuple[str, ...]
    n_slots: int
    n_pre: int
    root: int
    slots: dict[s.FormulaNode, int]
    atoms: tuple[s.Compare, ...]
    dstate_init: np.ndarray
    istate_init: np.ndarray


class _Lowering:
    def __init__(self, formula: Formula, dt: float) -> None:
        self.formula = formula
        self.dt = dt
        self.rows: list[list[int]] = []
        self.consts: list[float] = []
        self.inputs: list[str] = []
        self.memo: dict[object, int] = {}
        self.atoms: list[s.Compare] = []
        self.dstate: list[np.ndarray] = []
        self.istate: list[np.ndarray] = []
        """The initial state in chunks, one per operator (a window of 10^5 samples as one array:
        a list of that many Python numbers cost ~7 ms to convert for every monitor built)."""
        self.n_dstate = 0
        self.n_istate = 0
        self.n_slots = 0
        self.span: s.Span = (0, 0)
        """Where in the text the temporal operator being lowered is (for errors)."""

    def emit(
        self, op: int, x: int = 0, y: int = 0, p: int = 0, doff: int = 0, ioff: int = 0, key: object = None
    ) -> int:
        if key is not None and key in self.memo:
            return self.memo[key]
        dst = self.n_slots
        self.n_slots += 1
        self.rows.append([op, dst, x, y, p, doff, ioff])
        if key is not None:
            self.memo[key] = dst
        return dst

    def reserve(self, samples: int, span: s.Span) -> None:
        """Refuse, before allocating, a state beyond :data:`MAX_STATE_SAMPLES` in all."""
        total = self.n_dstate + samples
        if total > MAX_STATE_SAMPLES:
            raise SpecError(
                f"at dt = {self.dt:g} s the monitor would keep {total} past samples, more than the "
                f"limit of {MAX_STATE_SAMPLES} (about 16 MB)",
                self.formula.text,
                *span,
                hint="use a larger dt or shorter intervals",
            )

    def state(self, floats: int, fill: float, ints: int) -> tuple[int, int]:
        """Offsets of ``floats`` new float slots holding ``fill`` and ``ints`` new zeroed integer slots."""
        offsets = (self.n_dstate, self.n_istate)
        self.dstate.append(np.full(floats, fill, dtype=np.float64))
        self.istate.append(np.zeros(ints, dtype=np.int64))
        self.n_dstate += floats
        self.n_istate += ints
        return offsets

    # --- expressions and atoms (the input-only phase) ---------------------------------
    def expr(self, node: s.Expr) -> int:
        if node in self.memo:
            return self.memo[node]
        if isinstance(node, s.Number):
            self.consts.append(node.value)
            return self.emit(CONST, p=len(self.consts) - 1, key=node)
        if isinstance(node, s.Signal):
            if node.name not in self.inputs:
                self.inputs.append(node.name)
            return self.emit(LOAD, p=self.inputs.index(node.name), key=node)
        if isinstance(node, s.Negate):
            return self.emit(NEG, self.expr(node.operand), key=node)
        if isinstance(node, s.Arithmetic):
            return self.emit(_ARITHMETIC[node.op], self.expr(node.left), self.expr(node.right), key=node)
        if isinstance(node, s.Power):
            return self.power(node)
        raise TypeError(f"not an expression: {node!r}")

    def power(self, node: s.Power) -> int:
        n = abs(node.exponent)
        if n == 0:
            self.consts.append(1.0)
            return self.emit(CONST, p=len(self.consts) - 1, key=node)
        base = self.expr(node.base)
        product = base
        for _ in range(n - 1):
            product = self.emit(MUL, product, base)
        if node.exponent < 0:
            self.consts.append(1.0)
            one = self.emit(CONST, p=len(self.consts) - 1)
            product = self.emit(DIV, one, product)
        self.memo[node] = product
        return product

    def atom(self, node: s.Compare) -> int:
        if node in self.memo:
            return self.memo[node]
        left, right = self.expr(node.left), self.expr(node.right)
        x, y = (left, right) if node.op in (">", ">=") else (right, left)
        if node.scale == 1.0:
            slot = self.emit(SUB, x, y, key=node)
        else:  # the margin, then divided (IEEE division: the same float in C and numpy)
            margin = self.emit(SUB, x, y, key=("margin", node.op, node.left, node.right))
            slot = self.emit(DIV, margin, self.expr(s.Number(node.scale)), key=node)
        self.atoms.append(node)
        self.rows.append([CHECK, -1, slot, 0, len(self.atoms) - 1, 0, 0])
        return slot

    # --- formulas (the temporal phase) ------------------------------------------------
    def steps(self, interval: s.Interval | None) -> tuple[int, int | None]:
        if interval is None:
            return 0, None
        self.span = interval.span
        low = to_steps(interval.low, self.dt, self.formula.text, interval.span)
        high = to_steps(interval.high, self.dt, self.formula.text, interval.span) if interval.bounded else None
        return low, high

    def delay(self, x: int, steps: int, fill: float) -> int:
        if steps == 0:
            return x
        self.reserve(steps, self.span)
        doff, ioff = self.state(steps, fill, 1)
        return self.emit(DELAY, x, p=steps, doff=doff, ioff=ioff, key=("delay", x, steps, fill))

    def window(self, x: int, width: int | None, maximum: bool) -> int:
        if width is None:
            doff, ioff = self.state(1, -math.inf if maximum else math.inf, 0)
            return self.emit(ONCE_U if maximum else HIST_U, x, doff=doff, ioff=ioff, key=("window", x, None, maximum))
        if width == 1:
            return x
        self.reserve(width, self.span)
        doff, ioff = self.state(width, 0.0, 3 + width)
        return self.emit(
            ONCE_W if maximum else HIST_W, x, p=width, doff=doff, ioff=ioff, key=("window", x, width, maximum)
        )

    def formula_node(self, node: s.FormulaNode) -> int:
        if node in self.memo:
            return self.memo[node]
        if isinstance(node, s.Compare):
            return self.atom(node)
        if isinstance(node, s.Not):
            slot = self.emit(NEG, self.formula_node(node.operand), key=node)
        elif isinstance(node, (s.And, s.Or)):
            slot = self.emit(
                MIN if isinstance(node, s.And) else MAX,
                self.formula_node(node.left),
                self.formula_node(node.right),
                key=node,
            )
        elif isinstance(node, s.Implies):
            negated = self.emit(NEG, self.formula_node(node.left), key=s.Not(node.left))
            slot = self.emit(MAX, negated, self.formula_node(node.right), key=node)
        elif isinstance(node, (s.Once, s.Historically)):
            maximum = isinstance(node, s.Once)
            low, high = self.steps(node.interval)
            delayed = self.delay(self.formula_node(node.operand), low, -math.inf if maximum else math.inf)
            slot = self.window(delayed, None if high is None else high - low + 1, maximum)
        elif isinstance(node, s.Since):
            slot = self.since(node)
        elif isinstance(node, s.Prev):
            slot = self.delay(self.formula_node(node.operand), 1, -math.inf)
        else:
            raise TypeError(f"not a formula: {node!r}")
        self.memo[node] = slot
        return slot

    def since(self, node: s.Since) -> int:
        low, high = self.steps(node.interval)
        phi, psi = self.formula_node(node.left), self.formula_node(node.right)
        if high is None:
            doff, _ = self.state(1, -math.inf, 0)
            core = self.emit(SINCE_U, phi, psi, doff=doff, key=("since", phi, psi, None))
        else:
            width = high - low + 1
            self.reserve(width, self.span)
            doff, ioff = self.state(width, 0.0, 3 + width)
            core = self.emit(SINCE_W, phi, psi, p=width, doff=doff, ioff=ioff, key=("since", phi, psi, width))
        if low == 0:
            return core
        held = self.window(phi, low, maximum=False)
        return self.emit(MIN, held, self.delay(core, low, -math.inf))


def lower(formula: Formula, dt: float) -> Program:
    """Lower ``formula`` for step ``dt`` (SpecError with caret if a bound is not a multiple)."""
    dt = check_dt(dt)
    lowering = _Lowering(formula, dt)
    for node in s.walk(formula.root):  # atoms first: they form the input-only phase
        if isinstance(node, s.Compare):
            lowering.atom(node)
    n_pre = len(lowering.rows)
    root = lowering.formula_node(formula.root)
    slots = {node: lowering.memo[node] for node in formula.subformulas()}
    return Program(
        code=np.array(lowering.rows, dtype=np.int64).reshape(-1, 7),
        consts=np.array(lowering.consts or [0.0], dtype=np.float64),
        inputs=tuple(lowering.inputs),
        n_slots=lowering.n_slots,
        n_pre=n_pre,
        root=root,
        slots=slots,
        atoms=tuple(lowering.atoms),
        dstate_init=np.concatenate(lowering.dstate) if lowering.n_dstate else np.zeros(1),
        istate_init=np.concatenate(lowering.istate) if lowering.n_istate else np.zeros(1, dtype=np.int64),
    )
