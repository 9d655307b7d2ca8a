"""Which top-level clause of a conjunctive spec determines its robustness, sample by sample.

A spec's robustness is a min over its clauses, so at every sample one clause (or several,
tied) *determines* it: the others could change a little without changing rho. If the same
clause does so on every sample, shaping and prioritised replay built on rho only ever see that
clause. :func:`clause_attribution` counts, per top-level clause, the samples it determines.

Top-level clauses (docs/pstl.md, "Clause attribution"): strip every ``historically`` (``H``,
``A``) at the root of the formula, then take the operands of the ``and`` chain below,
flattened through nested ``and`` (it is associative, so ``(c1 and c2) and c3`` and
``c1 and (c2 and c3)`` have the same clauses c1, c2, c3); equal clauses count once. Because
``historically`` distributes over ``and`` (a min of mins), the robustness of the whole spec is
exactly, float for float, the min over the clauses of ``historically...(clause)``: that is the
value each clause contributes and is compared here. Other shapes (an ``or``, ``->``, ``since``,
``once``, ``not``, a lone atom at the top) have no such split and are refused with a SpecError.

Ties: at a sample where k clauses reach the minimum, each is credited 1/k of it (``share``, so
the shares sum to 1); ``attains`` counts every clause that reaches the minimum and ``alone``
only those that reach it alone.

Whether rho *warns about the right thing* (:func:`violation_warnings`): before each violation,
is the clause that determines rho the one that is about to be violated? A shaping or priority
signal built on rho points the learner at that clause; if another clause determines rho until
the violation happens, the warning came from the wrong place.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from pomsrl.monitor import syntax as s
from pomsrl.monitor.errors import SpecError
from pomsrl.monitor.formula import Formula, parse
from pomsrl.monitor.offline import evaluate_all
from pomsrl.monitor.printer import to_text
from pomsrl.monitor.resolve import Derived

TIE_RULE = "a sample where k clauses reach the minimum counts 1/k for each of them"

_TOP_WORDS = {
    s.Or: "an 'or'",
    s.Implies: "an implication '->'",
    s.Not: "a 'not'",
    s.Once: "a 'once'",
    s.Since: "a 'since'",
    s.Prev: "a 'prev'",
    s.Compare: "a single atom",
}


def top_level_clauses(formula: Formula | str) -> tuple[tuple[s.Historically, ...], tuple[s.FormulaNode, ...]]:
    """The outer ``historically`` operators (outermost first) and the top-level clauses.

    SpecError (caret at the part below the outer ``historically``) when that part is not a
    conjunction: then no clause can be said to determine rho.
    """
    if isinstance(formula, str):
        formula = parse(formula)
    wrappers: list[s.Historically] = []
    body = formula.root
    while isinstance(body, s.Historically):
        wrappers.append(body)
        body = body.operand
    if not isinstance(body, s.And):
        what = _TOP_WORDS.get(type(body), type(body).__name__)
        lone = " (one clause: it determines rho on every sample)" if isinstance(body, s.Compare) else ""
        start, end = body.span  # type: ignore[attr-defined]
        raise SpecError(
            f"clause attribution needs a conjunction 'c1 and c2 and ...' at the top of the spec (after any "
            f"outer historically); here the top is {what}{lone}",
            formula.text,
            start,
            end,
            hint="write the spec as historically[a, b](c1 and c2 and ...) or c1 and c2 and ...",
        )
    clauses: dict[s.FormulaNode, None] = {}
    stack: list[s.FormulaNode] = [body]
    while stack:
        node = stack.pop()
        if isinstance(node, s.And):
            stack += (node.right, node.left)  # left first: clauses in the order written
        else:
            clauses.setdefault(node, None)
    return tuple(wrappers), tuple(clauses)


def _wrap(clause: s.FormulaNode, wrappers: tuple[s.Historically, ...]) -> s.FormulaNode:
    for outer in reversed(wrappers):
        clause = s.Historically(clause, outer.interval)
    return clause


def clause_robustness(
    formula: Formula | str, trace: Mapping[str, np.ndarray], dt: float, derived: Iterable[Derived] = ()
) -> dict[str, np.ndarray]:
    """Per top-level clause (canonical text), the robustness it contributes at every sample:
    the clause under the spec's outer ``historically`` operators. Their elementwise min equals
    :func:`monitor.evaluate` of the spec exactly."""
    if isinstance(formula, str):
        formula = parse(formula)
    wrappers, clauses = top_level_clauses(formula)
    wrapped = [_wrap(clause, wrappers) for clause in clauses]
    root = wrapped[0]
    for node in wrapped[1:]:
        root = s.And(root, node)
    resolved, program, slots = evaluate_all(Formula(root, formula.text), trace, dt, derived)
    return {
        to_text(clause): slots[program.slots[resolved.nodes[node]]].copy()
        for clause, node in zip(clauses, wrapped, strict=True)
    }


@dataclass(frozen=True)
class ClauseAttribution:
    """On how many samples each top-level clause determines rho (see the module docstring).

    :param formula: the spec's canonical text.
    :param clauses: the top-level clauses' canonical texts, in the order written.
    :param samples: samples in the trace.
    :param share: per clause, the fraction of samples it determines, ties split (sum 1).
    :param attains: per clause, the fraction of samples where it equals rho (ties included).
    :param alone: per clause, the fraction of samples where it alone equals rho.
    :param tied: fraction of samples where two or more clauses equal rho.
    """

    formula: str
    clauses: tuple[str, ...]
    samples: int
    share: tuple[float, ...]
    attains: tuple[float, ...]
    alone: tuple[float, ...]
    tied: float

    @property
    def shares(self) -> dict[str, float]:
        """Clause text -> fraction of samples on which it determines rho (ties split)."""
        return dict(zip(self.clauses, self.share, strict=True))

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready record (what ``pomsrl spec eval --clauses-out`` writes)."""
        return {
            "formula": self.formula,
            "samples": self.samples,
            "tie_rule": TIE_RULE,
            "tied": self.tied,
            "clauses": [
                {"clause": clause, "share": share, "attains": attains, "alone": alone}
                for clause, share, attains, alone in zip(
                    self.clauses, self.share, self.attains, self.alone, strict=True
                )
            ],
        }


def pooled(attributions: Sequence[ClauseAttribution]) -> ClauseAttribution:
    """Several traces' attributions of one spec as one, each weighted by its samples (e.g. the
    episodes of an evaluation: each is a trace of its own, so none is concatenated)."""
    if not attributions or any(a.formula != attributions[0].formula for a in attributions):
        raise ValueError("pooling needs one or more attributions, all of the same spec")
    samples = np.array([a.samples for a in attributions], dtype=float)
    weights = samples / samples.sum() if samples.sum() else samples

    def mean(rows: Iterable[tuple[float, ...]]) -> tuple[float, ...]:
        return tuple((weights @ np.array(list(rows), dtype=float)).tolist())

    return ClauseAttribution(
        formula=attributions[0].formula,
        clauses=attributions[0].clauses,
        samples=int(samples.sum()),
        share=mean(a.share for a in attributions),
        attains=mean(a.attains for a in attributions),
        alone=mean(a.alone for a in attributions),
        tied=float(weights @ np.array([a.tied for a in attributions])),
    )


def clause_attribution(
    formula: Formula | str, trace: Mapping[str, np.ndarray], dt: float, derived: Iterable[Derived] = ()
) -> ClauseAttribution:
    """Count, per top-level clause, the samples of ``trace`` on which it determines rho."""
    if isinstance(formula, str):
        formula = parse(formula)
    values = clause_robustness(formula, trace, dt, derived)
    matrix = np.vstack(list(values.values()))
    n = matrix.shape[1]
    reaches = matrix == matrix.min(axis=0)
    count = reaches.sum(axis=0)

    def fraction(samples: np.ndarray) -> float:
        return float(samples.sum()) / n if n else 0.0

    return ClauseAttribution(
        formula=str(formula),
        clauses=tuple(values),
        samples=n,
        share=tuple(fraction(row) for row in reaches / np.maximum(count, 1)),
        attains=tuple(fraction(row) for row in reaches),
        alone=tuple(fraction(row & (count == 1)) for row in reaches),
        tied=fraction(count > 1),
    )


@dataclass(frozen=True)
class ViolationWarnings:
    """How often rho pointed at the right clause before the violations of one or more traces.

    A *violation onset* is a sample where rho < 0 after a sample with rho >= 0 (a trace that
    starts violated has no warning to give and counts no onset). Its *violated clauses* are the
    clauses below 0 at the onset. Every sample in the ``lead_time`` before an onset at which rho
    was still >= 0 is a *warning sample*; it is *right* to the extent that the clauses
    determining rho there are violated ones (ties credit 1/k, as in :class:`ClauseAttribution`).
    Traces add up: ``a + b`` counts both.

    :param lead_time: length of the window before each onset (s).
    :param onsets: violation onsets.
    :param samples: warning samples.
    :param right: warning samples whose rho came from a violated clause (ties split).
    """

    lead_time: float
    onsets: int = 0
    samples: int = 0
    right: float = 0.0

    @property
    def fraction(self) -> float:
        """Share of the warning samples on which rho came from the clause about to be violated
        (NaN without any)."""
        return self.right / self.samples if self.samples else float("nan")

    def __add__(self, other: ViolationWarnings) -> ViolationWarnings:
        if other.lead_time != self.lead_time:
            raise ValueError(f"cannot add warnings over {self.lead_time:g} s and {other.lead_time:g} s windows")
        return ViolationWarnings(
            self.lead_time, self.onsets + other.onsets, self.samples + other.samples, self.right + other.right
        )

    def describe(self) -> str:
        """One line on whether rho pointed at the clause about to be violated."""
        if not self.onsets:
            return "no violation onset"
        if not self.samples:
            return f"{self.onsets} violation onset(s), none with a satisfied sample before it"
        return (
            f"rho came from the clause then violated on {100 * self.fraction:.1f} % of the {self.samples} samples "
            f"in the {self.lead_time:g} s before the {self.onsets} violation onset(s)"
        )

    def to_dict(self) -> dict[str, float | None]:
        """A JSON-ready record; ``right`` is the fraction, None without warning samples."""
        fraction = self.fraction if self.samples else None
        return {"lead_time": self.lead_time, "onsets": self.onsets, "samples": self.samples, "right": fraction}

    @classmethod
    def from_dict(cls, record: Mapping[str, float | None]) -> ViolationWarnings:
        """The counts back from :meth:`to_dict`'s record (to describe a saved one)."""
        samples = int(record["samples"] or 0)
        return cls(
            float(record["lead_time"] or 0.0), int(record["onsets"] or 0), samples, (record["right"] or 0.0) * samples
        )


def violation_warnings(
    formula: Formula | str,
    trace: Mapping[str, np.ndarray],
    dt: float,
    derived: Iterable[Derived] = (),
    lead_time: float = 2.0,
) -> ViolationWarnings:
    """Before each violation of ``trace``, on how many samples rho came from the clause that is
    then violated (:class:`ViolationWarnings`); ``lead_time`` seconds before each onset."""
    values = np.vstack(list(clause_robustness(formula, trace, dt, derived).values()))
    rho = values.min(axis=0)
    reaches = values == rho
    window = max(1, round(lead_time / dt))
    warnings = ViolationWarnings(lead_time)
    for onset in (np.flatnonzero((rho[1:] < 0) & (rho[:-1] >= 0)) + 1).tolist():
        violated = values[:, onset] < 0
        before = np.arange(max(0, onset - window), onset)
        before = before[rho[before] >= 0]
        right = (reaches[:, before] & violated[:, None]).sum(axis=0) / reaches[:, before].sum(axis=0)
        warnings = warnings + ViolationWarnings(lead_time, 1, len(before), float(right.sum()))
    return warnings


def clause_shares(
    formula: Formula | str, trace: Mapping[str, np.ndarray], dt: float, derived: Iterable[Derived] = ()
) -> dict[str, float]:
    """Clause text -> fraction of the samples on which that top-level clause determines rho.

    Ties split equally (a sample where k clauses reach the minimum gives 1/k to each), so the
    fractions sum to 1; :func:`clause_attribution` gives the counts with and without ties.
    """
    return clause_attribution(formula, trace, dt, derived).shares
