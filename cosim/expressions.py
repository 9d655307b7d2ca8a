"""Arithmetic over FMU variables, as written in scenario files.

Connections and named signals are expressions such as ``front.x - front.length - ego.x`` or
``clamp(car.speed_kmh / 3.6, 0, 70)``. They are parsed with Python's own ``ast`` module, checked
against a small whitelist (numbers, ``instance.variable`` references, ``+ - * / **``, unary
minus and a few functions), and compiled once into a Python function of the master's value
buffer, so the per-step cost is one small function call and no parsing.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from pomsrl.cosim.errors import ScenarioError


def _clamp(value: float, low: float, high: float) -> float:
    return low if value < low else high if value > high else value


FUNCTIONS: Mapping[str, Callable[..., float]] = {
    "abs": abs,
    "min": min,
    "max": max,
    "sqrt": math.sqrt,
    "exp": math.exp,
    "sin": math.sin,
    "cos": math.cos,
    "clamp": _clamp,
}
"""Functions an expression may call, by name."""

ARITY: Mapping[str, tuple[int, int | None]] = {
    "abs": (1, 1),
    "min": (2, None),
    "max": (2, None),
    "sqrt": (1, 1),
    "exp": (1, 1),
    "sin": (1, 1),
    "cos": (1, 1),
    "clamp": (3, 3),
}
"""How many arguments each function takes: (least, most; None = any number)."""

MAX_DEPTH = 100
"""Deepest nesting of operators and calls an expression may have (Python's own parser and
compiler recurse per level; a scenario needs a handful)."""
MAX_LENGTH = 10_000
"""Longest expression text, in characters."""


def _power(base: float, exponent: float) -> float:
    """``base ** exponent`` over the reals: a negative base to a fractional power is a domain
    error (Python's ``**`` would return a complex number), an overflow an OverflowError."""
    return math.pow(base, exponent)


class ValueBuffer(Protocol):
    """What a compiled expression reads as ``v[i]``: the master's ctypes array, or any float sequence."""

    def __getitem__(self, index: int, /) -> float: ...


_BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}
_UNARY = {ast.USub: "-", ast.UAdd: "+"}


@dataclass(frozen=True)
class VariableRef:
    """A reference ``instance.variable`` inside an expression."""

    instance: str
    variable: str

    def __str__(self) -> str:
        return f"{self.instance}.{self.variable}"


@dataclass(frozen=True)
class Expression:
    """A parsed, validated expression; ``references`` lists the variables it reads, in order."""

    text: str
    tree: ast.expr
    references: tuple[VariableRef, ...]

    @property
    def single_reference(self) -> VariableRef | None:
        """The variable if the expression is just ``instance.variable``, else None."""
        if isinstance(self.tree, ast.Attribute) and len(self.references) == 1:
            return self.references[0]
        return None

    def source(self, slots: Mapping[VariableRef, int]) -> str:
        """Python source computing the expression from a buffer ``v`` (``v[slots[ref]]``)."""
        return _to_source(self.tree, slots)


def compile_tuple(sources: Sequence[str], name: str) -> Callable[[ValueBuffer], tuple[float, ...]]:
    """Compile sources from :meth:`Expression.source` into one ``f(v) -> tuple`` (one call per step).

    Only sources built from validated expressions may be passed: they are evaluated with no
    builtins but the whitelisted functions.
    """
    body = ", ".join(sources) + ("," if len(sources) == 1 else "")
    code = compile(f"lambda v: ({body})", f"<{name}>", "eval")
    return eval(code, {"__builtins__": {}, **FUNCTIONS, _POWER: _power})


_POWER = "__power"
"""The name ``**`` compiles to (not callable from a scenario: not in FUNCTIONS, and dunder)."""


def parse_expression(
    text: str, *, where: str, names: Collection[str] = (), names_instance: str = "action"
) -> Expression:
    """Parse ``text``; ``where`` names its place in the scenario for error messages.

    ``names`` are bare names the expression may use (an action target's expression names the
    actions); each reads as ``names_instance.name``, so it compiles like any other reference.
    """
    if not isinstance(text, str) or not text.strip():
        raise ScenarioError(f"{where}: expected an expression string, got {text!r}")
    if len(text) > MAX_LENGTH:
        raise ScenarioError(f"{where}: expression of {len(text)} characters; at most {MAX_LENGTH} are allowed")
    try:
        tree = ast.parse(text.strip(), mode="eval").body
    except (RecursionError, MemoryError):
        raise ScenarioError(
            f"{where}: expression {text[:40]!r}... nests too deeply; at most {MAX_DEPTH} levels are allowed"
        ) from None
    except SyntaxError as error:
        column = (error.offset or 1) - 1
        raise ScenarioError(
            f"{where}: cannot parse expression {text!r}:\n  {text.strip()}\n  {' ' * column}^ {error.msg}"
        ) from None
    if names:
        tree = _BareNames(set(names), names_instance).visit(tree)
    references: list[VariableRef] = []
    _check_depth(tree, text, where)
    _check(tree, text, where, references, sorted(names))
    return Expression(text=text.strip(), tree=tree, references=tuple(dict.fromkeys(references)))


class _BareNames(ast.NodeTransformer):
    """Rewrites the allowed bare names ``n`` into ``instance.n`` (the rest is left to :func:`_check`)."""

    def __init__(self, names: set[str], instance: str) -> None:
        self.names, self.instance = names, instance

    def visit_Name(self, node: ast.Name) -> ast.expr:
        if node.id in self.names:
            return ast.Attribute(value=ast.Name(id=self.instance, ctx=ast.Load()), attr=node.id, ctx=ast.Load())
        return node

    def visit_Call(self, node: ast.Call) -> ast.expr:
        """Function names are never rewritten, only the arguments."""
        node.args = [self.visit(argument) for argument in node.args]
        return node


def _check_depth(tree: ast.AST, text: str, where: str) -> None:
    """Refuse nesting deeper than MAX_DEPTH (walked without recursion)."""
    stack = [(tree, 1)]
    while stack:
        node, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise ScenarioError(
                f"{where}: expression {text.strip()[:40]!r}... nests {MAX_DEPTH}+ levels deep; at most {MAX_DEPTH} "
                "are allowed (simplify it, e.g. '- - x' is 'x')"
            )
        stack.extend((child, depth + 1) for child in ast.iter_child_nodes(node))


def _check(node: ast.AST, text: str, where: str, references: list[VariableRef], names: list[str]) -> None:
    """Reject everything outside the whitelist, collecting variable references."""
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float) and not isinstance(node.value, bool):
        try:
            finite = math.isfinite(float(node.value))
        except OverflowError:  # an integer beyond the doubles
            finite = False
        if not finite:
            number = ast.get_source_segment(text.strip(), node) or repr(node.value)
            raise ScenarioError(
                f"{where}: the number {number} in {text.strip()!r} is beyond the range of doubles (about 1.8e308); "
                "write a finite number"
            )
        return
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
        references.append(VariableRef(node.value.id, node.attr))
        return
    if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
        _check(node.left, text, where, references, names)
        _check(node.right, text, where, references, names)
        return
    if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
        _check(node.operand, text, where, references, names)
        return
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
        if node.func.id not in FUNCTIONS:
            raise ScenarioError(
                f"{where}: unknown function {node.func.id!r} in {text!r}; known: {', '.join(sorted(FUNCTIONS))}"
            )
        least, most = ARITY[node.func.id]
        if len(node.args) < least or (most is not None and len(node.args) > most) or _starred(node):
            wanted = f"{least}" if least == most else f"at least {least}" if most is None else f"{least}-{most}"
            raise ScenarioError(
                f"{where}: {node.func.id}() takes {wanted} argument{'s' if wanted != '1' else ''}, "
                f"{ast.unparse(node)!r} in {text.strip()!r} gives {len(node.args)}"
            )
        for argument in node.args:
            _check(argument, text, where, references, names)
        return
    if isinstance(node, ast.Name):
        hint = f"write it as instance.variable, e.g. ego.{node.id}"
        if names:
            hint = f"the names here are the actions ({', '.join(names)}) and instance.variable references"
        raise ScenarioError(f"{where}: bare name {node.id!r} in {text!r}: {hint}")
    raise ScenarioError(
        f"{where}: {ast.unparse(node)!r} is not allowed in {text!r}; expressions may use numbers, "
        f"instance.variable, + - * / **, and the functions {', '.join(sorted(FUNCTIONS))}"
    )


def _starred(node: ast.Call) -> bool:
    return any(isinstance(argument, ast.Starred) for argument in node.args)


def _to_source(node: ast.expr, slots: Mapping[VariableRef, int]) -> str:
    """Python source of the validated tree with references replaced by buffer reads."""
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)):
        return repr(float(node.value))
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
        return f"v[{slots[VariableRef(node.value.id, node.attr)]}]"
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
        return f"{_POWER}({_to_source(node.left, slots)}, {_to_source(node.right, slots)})"
    if isinstance(node, ast.BinOp):
        op = _BINARY[type(node.op)]
        return f"({_to_source(node.left, slots)} {op} {_to_source(node.right, slots)})"
    if isinstance(node, ast.UnaryOp):
        return f"({_UNARY[type(node.op)]}{_to_source(node.operand, slots)})"
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
        arguments = ", ".join(_to_source(a, slots) for a in node.args)
        return f"{node.func.id}({arguments})"
    raise AssertionError(f"unvalidated node {ast.dump(node)}")
