"""Recursive-descent parser from pSTL text to the typed AST of :mod:`monitor.syntax`.

One precedence ladder covers formulas and arithmetic (loosest first)::

    ->  (right-assoc)  <  or  <  and  <  since  <  not/historically/once/prev
    <  comparison  <  + -  <  * /  <  unary -  <  ^ integer  <  ( ... ), names, numbers

and the node types are checked as they are built, so ``(a + b) > 0`` and ``(a > 0) and b > 0``
both parse without backtracking. Nesting and tree height are bounded, so any input string
ends in a formula or a :class:`~monitor.errors.SpecError`, never in a RecursionError.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from pomsrl.monitor import syntax as s
from pomsrl.monitor.errors import SpecError
from pomsrl.monitor.lexer import FUTURE_OPERATORS, KEYWORDS, SYMBOL_HINTS, Token, tokenize

MAX_NESTING = 50
"""Most nested parentheses / prefix operators; each level costs ~11 Python frames."""

MAX_HEIGHT = 200
"""Tallest AST accepted (long and/or chains build tall left-deep trees)."""

MAX_EXPONENT = 16

_TEMPORAL_PREFIX = {"historically": s.Historically, "once": s.Once}

SCALE_HINT = (
    "write scale[c](atom): the atom's margin is divided by c, a positive number in the margin's "
    "units, e.g. scale[15](d_f > d_f_safe)"
)

_AFTER_SCALED_ATOM = (*s.COMPARISON_OPERATORS, "+", "-", "*", "/", "^")


class _Parser:
    def __init__(self, text: str, signals: frozenset[str] | None) -> None:
        self.text = text
        self.tokens = tokenize(text)
        self.index = 0
        self.token = self.tokens[0]
        """The current token (an attribute, not a property: the parser reads it constantly)."""
        self.signals = signals
        self.nesting = 0
        self.heights: dict[int, int] = {}
        self.scaled: set[int] = set()
        """ids of the atoms written with ``scale[...]`` (``scale[1]`` included), to refuse a second one."""

    # --- helpers ---------------------------------------------------------------------
    def advance(self) -> Token:
        token = self.token
        if token.kind != "end":
            self.index += 1
            self.token = self.tokens[self.index]
        return token

    def canonical(self, token: Token) -> str:
        return KEYWORDS[token.text] if token.kind == "keyword" else token.kind

    def error(self, message: str, token: Token | None = None, hint: str = "") -> SpecError:
        token = token or self.token
        return SpecError(message, self.text, token.start, token.end, hint)

    def describe(self, token: Token) -> str:
        return "the end of the spec" if token.kind == "end" else repr(token.text)

    def expect(self, kind: str, what: str, hint: str = "") -> Token:
        if self.token.kind != kind:
            raise self.error(f"expected {what} but found {self.describe(self.token)}", hint=hint)
        return self.advance()

    def make(self, node_type: type, *args: object, start: int) -> s.Node:
        """Build a node spanning ``start`` .. end of the previous token, bounding the height."""
        end = self.tokens[self.index - 1].end if self.index else start
        node = node_type(*args, span=(start, max(end, start + 1)))
        height = 1 + max((self.heights.get(id(c), 1) for c in s.children(node)), default=0)
        if height > MAX_HEIGHT:
            raise SpecError(
                f"spec is too deep (more than {MAX_HEIGHT} nested operators)",
                self.text,
                start,
                end,
                hint="split the spec, or declare parts as derived signals",
            )
        self.heights[id(node)] = height
        return node

    def enter(self) -> None:
        self.nesting += 1
        if self.nesting > MAX_NESTING:
            raise self.error(
                f"spec is nested too deeply (more than {MAX_NESTING} levels)",
                hint="remove redundant parentheses or split the spec",
            )

    def parenthesised(self, open_paren: Token) -> s.Node:
        """What stands between ``open_paren`` (the current token) and its ``)``, which must follow."""
        self.advance()
        self.enter()
        inner = self.implies()
        self.nesting -= 1
        if self.token.kind != ")":
            raise SpecError(
                f"unbalanced parenthesis: expected ')' but found {self.describe(self.token)}",
                self.text,
                open_paren.start,
                open_paren.end,
                hint=f"close the '(' at column {open_paren.start + 1}",
            )
        self.advance()
        return inner

    def as_formula(self, node: s.Node) -> s.FormulaNode:
        if isinstance(node, s.FormulaNode):
            return node
        start, end = node.span  # type: ignore[attr-defined]
        raise SpecError(
            "a number-valued expression is used where a formula is expected",
            self.text,
            start,
            end,
            hint="compare it with something, e.g. 'x > 0'",
        )

    def as_expr(self, node: s.Node) -> s.Expr:
        if isinstance(node, s.Expr):
            return node
        start, end = node.span  # type: ignore[attr-defined]
        raise SpecError(
            "a formula is used where a number-valued expression is expected",
            self.text,
            start,
            end,
            hint="arithmetic and comparisons apply to signals and numbers, not to formulas",
        )

    # --- grammar ---------------------------------------------------------------------
    def parse(self) -> s.FormulaNode:
        if self.token.kind == "end":
            raise self.error("empty spec", hint="write a formula, e.g. 'historically[0, 2](x > 0)'")
        node = self.implies()
        if self.token.kind != "end":
            hint = SYMBOL_HINTS.get(
                self.token.kind, "join formulas with 'and', 'or', '->' or 'since'; check for a missing operator"
            )
            raise self.error(f"unexpected {self.describe(self.token)} after a complete formula", hint=hint)
        return self.as_formula(node)

    def implies(self) -> s.Node:
        start = self.token.start
        left = self.disjunction()
        if self.token.kind == "->":
            self.advance()
            self.enter()
            right = self.implies()
            self.nesting -= 1
            return self.make(s.Implies, self.as_formula(left), self.as_formula(right), start=start)
        return left

    def disjunction(self) -> s.Node:
        start = self.token.start
        node = self.conjunction()
        while self.canonical(self.token) == "or":
            self.advance()
            right = self.conjunction()
            node = self.make(s.Or, self.as_formula(node), self.as_formula(right), start=start)
        return node

    def conjunction(self) -> s.Node:
        start = self.token.start
        node = self.since()
        while self.canonical(self.token) == "and":
            self.advance()
            right = self.since()
            node = self.make(s.And, self.as_formula(node), self.as_formula(right), start=start)
        return node

    def since(self) -> s.Node:
        start = self.token.start
        node = self.prefix()
        while self.canonical(self.token) == "since":
            self.advance()
            interval = self.interval()
            right = self.prefix()
            node = self.make(s.Since, self.as_formula(node), self.as_formula(right), interval, start=start)
        return node

    def prefix(self) -> s.Node:
        token = self.token
        word = self.canonical(token)
        if word == "scale":
            return self.scaled_atom()
        if word not in ("not", "historically", "once", "prev"):
            return self.comparison()
        self.advance()
        self.enter()
        interval = self.interval() if word in _TEMPORAL_PREFIX else None
        if word == "prev" and self.token.kind == "[":
            raise self.error("'prev' takes no interval", hint="for a delay of k steps use 'once[k*dt, k*dt] f'")
        operand = self.as_formula(self.prefix())
        self.nesting -= 1
        if word == "not":
            return self.make(s.Not, operand, start=token.start)
        if word == "prev":
            return self.make(s.Prev, operand, start=token.start)
        return self.make(_TEMPORAL_PREFIX[word], operand, interval, start=token.start)

    def scaled_atom(self) -> s.Node:
        """``scale[c](left op right)``: one atom whose margin is divided by ``c`` (> 0, finite).

        The parentheses are required and must hold exactly one comparison, so the scale can
        only be read as applying to that whole atom (never to one side of it).
        """
        keyword = self.advance()
        if self.token.kind != "[":
            raise self.error(
                f"expected '[' with the scale after 'scale' but found {self.describe(self.token)}",
                hint=SCALE_HINT + "; 'scale' is a reserved word, not a signal name",
            )
        self.advance()
        value = self.scale_value()
        self.expect("]", "']' closing the scale", hint=SCALE_HINT)
        open_paren = self.token
        if open_paren.kind != "(":
            raise self.error(
                f"expected '(' with the atom after 'scale[...]' but found {self.describe(open_paren)}", hint=SCALE_HINT
            )
        inner = self.parenthesised(open_paren)
        start, end = inner.span  # type: ignore[attr-defined]
        if not isinstance(inner, s.Compare):
            what = "a number-valued expression" if isinstance(inner, s.Expr) else f"'{_kind(inner)}'"
            raise SpecError(
                f"scale applies to one atom (a comparison), not to {what}",
                self.text,
                start,
                end,
                hint="scale each atom, e.g. scale[10](a > 0) and scale[2](b > 0)"
                if isinstance(inner, s.FormulaNode)
                else "put the whole comparison inside the parentheses, e.g. scale[15](d_f > d_f_safe)",
            )
        if id(inner) in self.scaled:
            raise SpecError(
                "this atom is already scaled", self.text, start, end, hint="give one scale, the product of the two"
            )
        if self.token.kind in _AFTER_SCALED_ATOM:
            raise self.error(
                f"a scaled atom is a formula, not a number: it cannot be followed by {self.token.text!r}",
                hint="put the whole comparison inside the parentheses: scale[15](d_f - 2 > d_f_safe)",
            )
        node = self.make(s.Compare, inner.op, inner.left, inner.right, value, start=keyword.start)
        self.scaled.add(id(node))
        return node

    def scale_value(self) -> float:
        token = self.token
        if token.kind == "-":
            minus = self.advance()
            end = self.token.end if self.token.kind == "number" else minus.end
            raise SpecError("a scale must be a positive number", self.text, minus.start, end, hint=SCALE_HINT)
        if token.kind == "keyword" and token.text == "inf":
            raise self.error("a scale must be finite (dividing by inf would make every margin 0)", hint=SCALE_HINT)
        if token.kind != "number":
            raise self.error(f"expected a number (the scale) but found {self.describe(token)}", hint=SCALE_HINT)
        self.advance()
        value = self.number_value(token)
        if value == 0.0:
            raise self.error(
                f"a scale must be > 0, got {token.text} (a margin cannot be divided by 0)", token, hint=SCALE_HINT
            )
        return value

    def interval(self) -> s.Interval | None:
        if self.token.kind != "[":
            return None
        open_bracket = self.advance()
        low = self.bound("the lower bound (seconds)", allow_inf=False)
        if self.token.kind not in (",", ":"):
            raise self.error(
                f"expected ',' in the interval but found {self.describe(self.token)}",
                hint="write intervals as [a, b] in seconds, e.g. [0, 2]",
            )
        self.advance()
        high = self.bound("the upper bound (seconds) or 'inf'", allow_inf=True)
        close = self.expect("]", "']' closing the interval", hint="write intervals as [a, b]")
        if low > high:
            raise SpecError(
                f"empty interval: lower bound {low:g} > upper bound {high:g}",
                self.text,
                open_bracket.start,
                close.end,
                hint="write [a, b] with a <= b",
            )
        return s.Interval(low, high, span=(open_bracket.start, close.end))

    def bound(self, what: str, allow_inf: bool) -> float:
        token = self.token
        if token.kind == "keyword" and token.text == "inf":
            if not allow_inf:
                raise self.error("the lower bound of an interval cannot be inf", hint="write [a, inf] with a finite a")
            self.advance()
            return math.inf
        if token.kind == "-":
            raise self.error(
                "interval bounds must be >= 0", hint="past-time intervals count seconds back from now: [0, 2]"
            )
        self.expect("number", what)
        return self.number_value(token)

    def number_value(self, token: Token) -> float:
        value = float(token.text)
        if math.isinf(value):
            raise self.error(f"number {token.text} is out of range", token, hint="use a float below 1.8e308")
        return value

    def comparison(self) -> s.Node:
        start = self.token.start
        left = self.additive()
        if self.token.kind in s.COMPARISON_OPERATORS:
            op = self.advance().kind
            right = self.additive()
            if self.token.kind in s.COMPARISON_OPERATORS:
                raise self.error("chained comparisons are not supported", hint="write 'a < x and x < b'")
            return self.make(s.Compare, op, self.as_expr(left), self.as_expr(right), start=start)
        return left

    def additive(self) -> s.Node:
        start = self.token.start
        node = self.multiplicative()
        while self.token.kind in ("+", "-"):
            op = self.advance().kind
            right = self.multiplicative()
            node = self.make(s.Arithmetic, op, self.as_expr(node), self.as_expr(right), start=start)
        return node

    def multiplicative(self) -> s.Node:
        start = self.token.start
        node = self.sign()
        while self.token.kind in ("*", "/"):
            op = self.advance().kind
            right = self.sign()
            node = self.make(s.Arithmetic, op, self.as_expr(node), self.as_expr(right), start=start)
        return node

    def sign(self) -> s.Node:
        if self.token.kind != "-":
            return self.power()
        start = self.advance().start
        self.enter()
        operand = self.as_expr(self.sign())
        self.nesting -= 1
        return self.make(s.Negate, operand, start=start)

    def power(self) -> s.Node:
        start = self.token.start
        base = self.primary()
        if self.token.kind != "^":
            return base
        self.advance()
        negative = self.token.kind == "-"
        if negative:
            self.advance()
        token = self.expect("number", "an integer exponent after '^'")
        value = self.number_value(token)
        if value != int(value) or value > MAX_EXPONENT:
            raise self.error(
                f"exponent {token.text} is not an integer in 0..{MAX_EXPONENT}",
                token,
                hint="only integer powers are supported (they expand into exact "
                "multiplications); for other powers declare a derived signal",
            )
        exponent = -int(value) if negative else int(value)
        return self.make(s.Power, self.as_expr(base), exponent, start=start)

    def primary(self) -> s.Node:
        token = self.token
        if token.kind == "number":
            self.advance()
            return self.make(s.Number, self.number_value(token), start=token.start)
        if token.kind == "name":
            return self.signal()
        if token.kind == "(":
            return self.parenthesised(token)
        if token.kind == ")":
            raise self.error("unbalanced parenthesis: ')' without a matching '('")
        if token.kind in SYMBOL_HINTS:
            raise self.error(f"unknown operator {token.text!r}", hint=SYMBOL_HINTS[token.kind])
        raise self.error(f"expected a signal, a number or '(' but found {self.describe(token)}")

    def signal(self) -> s.Node:
        token = self.advance()
        name = token.text
        if self.token.kind in ("[", "("):
            hint = (
                "pSTL is past-time: use historically/once/since/prev"
                if name in FUTURE_OPERATORS
                else "operators are not, and, or, ->, historically (H, A), once (O, P), since (S), prev; "
                "scale[c](atom) divides an atom's margin"
            )
            raise self.error(f"unknown operator {name!r}", token, hint=hint)
        if self.signals is not None and name not in self.signals:
            known = ", ".join(sorted(self.signals)) or "(none)"
            raise self.error(f"unknown signal {name!r}", token, hint=f"known signals: {known}")
        return self.make(s.Signal, name, start=token.start)


def _kind(node: s.Node) -> str:
    """The operator word of a formula node, for messages."""
    words = {s.And: "and", s.Or: "or", s.Implies: "->", s.Not: "not", s.Once: "once", s.Prev: "prev"}
    words |= {s.Historically: "historically", s.Since: "since"}
    return words.get(type(node), type(node).__name__)


def parse_node(text: str, signals: Iterable[str] | None = None) -> s.FormulaNode:
    """Parse ``text`` into a formula AST; SpecError (with caret and hint) on any problem.

    :param signals: the names the spec may use; ``None`` accepts any name.
    """
    if not isinstance(text, str):
        raise SpecError(f"a spec must be a string, not {type(text).__name__}")
    known = None if signals is None else frozenset(signals)
    return _Parser(text, known).parse()


def parse_expression(text: str, signals: Iterable[str] | None = None) -> s.Expr:
    """Parse a number-valued expression such as ``1.0*v + v^2/16`` (used by derived signals)."""
    if not isinstance(text, str):
        raise SpecError(f"an expression must be a string, not {type(text).__name__}")
    parser = _Parser(text, None if signals is None else frozenset(signals))
    if parser.token.kind == "end":
        raise parser.error("empty expression", hint="write e.g. '1.0*v + v^2/16'")
    node = parser.additive()
    if parser.token.kind != "end":
        raise parser.error(
            f"unexpected {parser.describe(parser.token)} after the expression",
            hint="an expression uses signals, numbers, + - * / ^ and parentheses",
        )
    return parser.as_expr(node)
