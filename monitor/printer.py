"""Print an AST back to pSTL text that parses to an equal AST.

Every binary node is parenthesised and numbers are printed with ``repr`` (shortest
round-tripping form), so the round trip never depends on precedence or float formatting.
"""

from __future__ import annotations

import math

from pomsrl.monitor import syntax as s

_FORMULA_BINARY = {s.And: "and", s.Or: "or", s.Implies: "->"}


def _number(value: float) -> str:
    return "inf" if math.isinf(value) else repr(float(value))


def _interval(interval: s.Interval | None) -> str:
    if interval is None:
        return ""
    return f"[{_number(interval.low)}, {_number(interval.high)}]"


def to_text(node: s.Node) -> str:
    """The canonical text of ``node`` (recursion is safe: the parser bounds the depth).

    Prefix operators (not, once, historically, prev) bind tighter than every binary one, so
    they are printed without parentheses of their own: the text nests exactly as deep as the
    formula, and every formula the parser accepts prints to a text it accepts again (with
    parentheses around each, 25 stacked prefixes printed 50 levels, beyond the parser's bound).
    """
    if isinstance(node, s.Number):
        return _number(node.value)
    if isinstance(node, s.Signal):
        return node.name
    if isinstance(node, s.Negate):
        return f"(-{to_text(node.operand)})"
    if isinstance(node, s.Arithmetic):
        return f"({to_text(node.left)} {node.op} {to_text(node.right)})"
    if isinstance(node, s.Power):
        return f"({to_text(node.base)} ^ {node.exponent})"
    if isinstance(node, s.Compare):
        atom = f"({to_text(node.left)} {node.op} {to_text(node.right)})"
        return atom if node.scale == 1.0 else f"scale[{_number(node.scale)}]{atom}"
    if isinstance(node, s.Not):
        return f"not {_operand(node.operand)}"
    if isinstance(node, (s.And, s.Or, s.Implies)):
        return f"({to_text(node.left)} {_FORMULA_BINARY[type(node)]} {to_text(node.right)})"
    if isinstance(node, s.Once):
        return f"once{_interval(node.interval)} {_operand(node.operand)}"
    if isinstance(node, s.Historically):
        return f"historically{_interval(node.interval)} {_operand(node.operand)}"
    if isinstance(node, s.Since):
        return f"({to_text(node.left)} since{_interval(node.interval)} {to_text(node.right)})"
    if isinstance(node, s.Prev):
        return f"prev {_operand(node.operand)}"
    raise TypeError(f"not a pSTL node: {node!r}")


def _operand(node: s.Node) -> str:
    """A prefix operator's operand: an atom without its parentheses (a prefix takes a whole
    comparison), so the text nests no deeper than the formula. A scaled atom keeps its
    parentheses: ``scale[c](...)`` requires them."""
    text = to_text(node)
    return text[1:-1] if isinstance(node, s.Compare) and node.scale == 1.0 else text


def tree(node: s.Node, indent: str = "") -> str:
    """An indented outline of the AST, one node per line (for ``pomsrl spec check``)."""
    lines = []
    stack: list[tuple[s.Node, int]] = [(node, 0)]
    while stack:
        current, level = stack.pop()
        lines.append(f"{indent}{'  ' * level}{_label(current)}")
        stack.extend((child, level + 1) for child in reversed(s.children(current)))
    return "\n".join(lines)


def _label(node: s.Node) -> str:
    name = type(node).__name__
    if isinstance(node, s.Number):
        return f"Number {_number(node.value)}"
    if isinstance(node, s.Signal):
        return f"Signal {node.name}"
    if isinstance(node, s.Compare) and node.scale != 1.0:
        return f"{name} {node.op} (scale {_number(node.scale)})"
    if isinstance(node, (s.Arithmetic, s.Compare)):
        return f"{name} {node.op}"
    if isinstance(node, s.Power):
        return f"Power ^{node.exponent}"
    interval = getattr(node, "interval", None)
    if isinstance(node, s.TEMPORAL):
        return f"{name} {_interval(interval) or '[0, inf) (unbounded)'}"
    return name
