"""Safe arithmetic on shape parameters, for object definitions.

Definitions write sizes and keypoints as expressions such as ``"-length/2"`` or
``"radius*cos(30)"``. They are parsed with :mod:`ast` and only numbers, parameter names,
+ - * / ** and a few functions are allowed: a definition file can never run code.
Angles given to the trigonometric functions are in degrees.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Mapping
from functools import lru_cache

_FUNCS = {
    "sin": lambda d: math.sin(math.radians(d)),
    "cos": lambda d: math.cos(math.radians(d)),
    "tan": lambda d: math.tan(math.radians(d)),
    "sqrt": math.sqrt,
    "min": min,
    "max": max,
    "abs": abs,
}
_CONSTS = {"pi": math.pi}
_BINOPS = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
}


class ExpressionError(ValueError):
    pass


def names_in(expr: str | float | int) -> set[str]:
    """Parameter names an expression refers to (functions and constants excluded)."""
    if not isinstance(expr, str):
        return set()
    tree = _parse(expr)
    return {
        n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and n.id not in _FUNCS
    } - set(_CONSTS)


@lru_cache(maxsize=4096)
def _parse(expr: str) -> ast.Expression:
    if len(expr) > 500:
        raise ExpressionError("expression longer than 500 characters")
    try:
        return ast.parse(expr, mode="eval")
    except SyntaxError as e:
        raise ExpressionError(f"cannot parse {expr!r}") from e


def evaluate(expr: str | float | int, params: Mapping[str, float]) -> float:
    """The value of `expr` with the given parameters (metres, degrees for trig functions)."""
    if isinstance(expr, bool):
        raise ExpressionError("a boolean is not a number")
    if isinstance(expr, int | float):
        return float(expr)
    if not isinstance(expr, str):
        raise ExpressionError(f"expected a number or an expression string, got {type(expr).__name__}")
    value = _compiled(expr)(params)
    if not math.isfinite(value):
        raise ExpressionError(f"{expr!r} is not finite")
    return float(value)


@lru_cache(maxsize=4096)
def _compiled(expr: str):
    """The expression as a function of the parameters, made once: a tree of closures that do
    the same arithmetic in the same order as walking the syntax tree would (so the same
    values), and raise the same errors at the same points."""
    return _compile(_parse(expr).body, expr)


def _compile(node: ast.AST, src: str):
    return _leaf(node, src) or _operation(node, src) or _call(node, src) or _not_allowed(src)


def _leaf(node: ast.AST, src: str):
    """A number or a name, else None."""
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float) and not isinstance(
        node.value, bool
    ):
        value = float(node.value)
        return lambda params: value
    if not isinstance(node, ast.Name):
        return None
    name = node.id

    def name_value(params):
        if name in params:
            return float(params[name])
        if name in _CONSTS:
            return _CONSTS[name]
        raise ExpressionError(f"unknown name {name!r} in {src!r}")
    return name_value


def _operation(node: ast.AST, src: str):
    """A sign or an arithmetic operation, else None."""
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        operand = _compile(node.operand, src)
        if isinstance(node.op, ast.USub):
            return lambda params: -operand(params)
        return operand
    if not (isinstance(node, ast.BinOp) and type(node.op) in _BINOPS):
        return None
    op, left, right = _BINOPS[type(node.op)], _compile(node.left, src), _compile(node.right, src)

    def binary(params):
        a, b = left(params), right(params)
        try:
            return op(a, b)
        except (ZeroDivisionError, OverflowError) as e:
            raise ExpressionError(f"{src!r}: {e}") from e
    return binary


def _call(node: ast.AST, src: str):
    """A call of one of the allowed functions, else None."""
    if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
            and node.func.id in _FUNCS and not node.keywords):
        return None
    fn, args = _FUNCS[node.func.id], [_compile(a, src) for a in node.args]

    def call(params):
        values = [a(params) for a in args]
        try:
            return float(fn(*values))
        except (TypeError, ValueError) as e:
            raise ExpressionError(f"{src!r}: {e}") from e
    return call


def _not_allowed(src: str):
    def not_allowed(params):
        raise ExpressionError(f"{src!r}: only numbers, parameter names, + - * / ** and "
                              f"{', '.join(sorted(_FUNCS))} are allowed")
    return not_allowed
