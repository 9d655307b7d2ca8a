"""pSTL specifications and their online robustness monitor (knows nothing of cars).

Public API (see README "The monitor API" and docs/pstl.md)::

    formula = monitor.parse("historically[0, 2]((d_f > d_f_safe) and once[0, 2](d_b > d_b_safe))")
    formula.horizon(), formula.horizon_steps(dt)
    monitor.evaluate(formula, trace, dt, derived=...)      # offline, every sample
    m = monitor.OnlineMonitor(formula, dt, derived=...)    # m.update(sample) -> float
    b = monitor.BatchMonitor(formula, dt, n, derived=...)  # b.update(columns) -> (n,) array
    monitor.clause_shares(formula, trace, dt, derived=...)  # {top-level clause: share of samples}
    monitor.violation_warnings(formula, trace, dt, derived=...)  # did rho point at the clause then violated?
"""

from pomsrl.monitor.clauses import (
    ClauseAttribution,
    ViolationWarnings,
    clause_attribution,
    clause_robustness,
    clause_shares,
    pooled,
    violation_warnings,
)
from pomsrl.monitor.derived import DerivedSignal, ExpressionSignal, expression_signal
from pomsrl.monitor.errors import KernelError, MonitorError, SignalError, SpecError
from pomsrl.monitor.formula import Formula, parse
from pomsrl.monitor.offline import evaluate
from pomsrl.monitor.online import BatchMonitor, OnlineMonitor

__all__ = [
    "BatchMonitor",
    "ClauseAttribution",
    "DerivedSignal",
    "ExpressionSignal",
    "Formula",
    "KernelError",
    "MonitorError",
    "OnlineMonitor",
    "SignalError",
    "SpecError",
    "ViolationWarnings",
    "clause_attribution",
    "clause_robustness",
    "clause_shares",
    "evaluate",
    "expression_signal",
    "parse",
    "pooled",
    "violation_warnings",
]
