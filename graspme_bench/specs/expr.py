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
    value = _eval(_parse(expr).body, params, expr)
    if not math.isfinite(value):
        raise ExpressionError(f"{expr!r} is not finite")
    return float(value)


def _eval(node: ast.AST, params: Mapping[str, float], src: str) -> float:
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float) and not isinstance(
        node.value, bool
    ):
        return float(node.value)
    if isinstance(node, ast.Name):
        if node.id in params:
            return float(params[node.id])
        if node.id in _CONSTS:
            return _CONSTS[node.id]
        raise ExpressionError(f"unknown name {node.id!r} in {src!r}")
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        v = _eval(node.operand, params, src)
        return -v if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        a, b = _eval(node.left, params, src), _eval(node.right, params, src)
        try:
            return _BINOPS[type(node.op)](a, b)
        except (ZeroDivisionError, OverflowError) as e:
            raise ExpressionError(f"{src!r}: {e}") from e
    if (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id in _FUNCS
        and not node.keywords
    ):
        args = [_eval(a, params, src) for a in node.args]
        try:
            return float(_FUNCS[node.func.id](*args))
        except (TypeError, ValueError) as e:
            raise ExpressionError(f"{src!r}: {e}") from e
    raise ExpressionError(f"{src!r}: only numbers, parameter names, + - * / ** and "
                          f"{', '.join(sorted(_FUNCS))} are allowed")
