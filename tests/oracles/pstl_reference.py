"""Test oracles written straight from the definitions in DESIGN.md, independent of monitor/.

``robustness`` evaluates a formula at every sample by brute force: for each t it loops over
the window I(t, [a, b]) = [t-b, t-a] ∩ [0, t] exactly as the definition reads (O(n·w), fine
for test traces). ``satisfied`` is the Boolean semantics with strict/non-strict atoms.
Only the AST classes are shared with the code under test.
"""

from __future__ import annotations

import math

import numpy as np

from pomsrl.monitor import syntax as s


def _window(t: int, low: int, high: float) -> range:
    start = 0 if math.isinf(high) else max(0, t - int(high))
    return range(start, t - low + 1)  # empty when t < low


def _steps(interval: s.Interval | None, dt: float) -> tuple[int, float]:
    if interval is None:
        return 0, math.inf
    return round(interval.low / dt), interval.high if math.isinf(interval.high) else round(interval.high / dt)


def expression(node: s.Expr, trace: dict[str, np.ndarray], t: int) -> np.float64:
    """Value of an arithmetic expression at sample t (powers as repeated products)."""
    if isinstance(node, s.Number):
        return np.float64(node.value)
    if isinstance(node, s.Signal):
        return np.float64(trace[node.name][t])
    if isinstance(node, s.Negate):
        return -expression(node.operand, trace, t)
    if isinstance(node, s.Power):
        base = expression(node.base, trace, t)
        value = np.float64(1.0)
        if node.exponent != 0:
            value = base
            for _ in range(abs(node.exponent) - 1):
                value = value * base
        return np.float64(1.0) / value if node.exponent < 0 else value
    left, right = expression(node.left, trace, t), expression(node.right, trace, t)
    with np.errstate(all="ignore"):
        if node.op == "+":
            return left + right
        if node.op == "-":
            return left - right
        if node.op == "*":
            return left * right
        return left / right


def robustness(node: s.FormulaNode, trace: dict[str, np.ndarray], dt: float = 1.0) -> list[float]:
    """rho(node, t) for every t of the trace, by brute force over each window."""
    n = len(next(iter(trace.values())))
    return [_rho(node, trace, dt, t, {}) for t in range(n)]


def _rho(node: s.FormulaNode, trace: dict, dt: float, t: int, memo: dict) -> float:
    key = (id(node), t)
    if key in memo:
        return memo[key]
    rho = lambda f, u: _rho(f, trace, dt, u, memo)
    if isinstance(node, s.Compare):
        left, right = expression(node.left, trace, t), expression(node.right, trace, t)
        margin = left - right if node.op in (">", ">=") else right - left
        value = float(margin / np.float64(node.scale))  # scale[c](...): the margin over c (1 when unscaled)
    elif isinstance(node, s.Not):
        value = -rho(node.operand, t)
    elif isinstance(node, s.And):
        value = min(rho(node.left, t), rho(node.right, t))
    elif isinstance(node, s.Or):
        value = max(rho(node.left, t), rho(node.right, t))
    elif isinstance(node, s.Implies):
        value = max(-rho(node.left, t), rho(node.right, t))
    elif isinstance(node, s.Prev):
        value = rho(node.operand, t - 1) if t >= 1 else -math.inf
    elif isinstance(node, s.Once):
        value = max((rho(node.operand, u) for u in _window(t, *_steps(node.interval, dt))), default=-math.inf)
    elif isinstance(node, s.Historically):
        value = min((rho(node.operand, u) for u in _window(t, *_steps(node.interval, dt))), default=math.inf)
    elif isinstance(node, s.Since):
        value = max(
            (
                min([rho(node.right, u)] + [rho(node.left, v) for v in range(u + 1, t + 1)])
                for u in _window(t, *_steps(node.interval, dt))
            ),
            default=-math.inf,
        )
    else:
        raise TypeError(node)
    memo[key] = value
    return value


def satisfied(node: s.FormulaNode, trace: dict, dt: float, t: int) -> bool:
    """Boolean semantics of DESIGN.md at sample t (``>`` strict, ``>=`` not)."""
    sat = lambda f, u: satisfied(f, trace, dt, u)
    if isinstance(node, s.Compare):
        left, right = expression(node.left, trace, t), expression(node.right, trace, t)
        return bool({">": left > right, ">=": left >= right, "<": left < right, "<=": left <= right}[node.op])
    if isinstance(node, s.Not):
        return not sat(node.operand, t)
    if isinstance(node, s.And):
        return sat(node.left, t) and sat(node.right, t)
    if isinstance(node, s.Or):
        return sat(node.left, t) or sat(node.right, t)
    if isinstance(node, s.Implies):
        return (not sat(node.left, t)) or sat(node.right, t)
    if isinstance(node, s.Prev):
        return t >= 1 and sat(node.operand, t - 1)
    window = _window(t, *_steps(node.interval, dt))  # type: ignore[attr-defined]
    if isinstance(node, s.Once):
        return any(sat(node.operand, u) for u in window)
    if isinstance(node, s.Historically):
        return all(sat(node.operand, u) for u in window)
    return any(sat(node.right, u) and all(sat(node.left, v) for v in range(u + 1, t + 1)) for u in window)
