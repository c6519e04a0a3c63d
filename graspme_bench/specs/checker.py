"""Reading a parsed TOML table field by field: every refusal is one DefinitionError that names
the file and the field. Shared by the object definition and split spec readers."""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from pathlib import Path
from typing import Any

from graspme_bench.errors import DefinitionError
from graspme_bench.specs.expr import ExpressionError, evaluate, names_in

Expr = str | float  # a number, or an expression of the shape parameters (see expr.py)


class Checker:
    """Reads fields from a parsed TOML table, raising DefinitionError that names the field."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, field: str, message: str) -> DefinitionError:
        return DefinitionError(self.source, field, message)

    def only(self, table: dict, allowed: set[str] | dict, where: str) -> None:
        for key in table:
            if key not in allowed:
                raise self.fail(f"{where}{key}", f"unknown field (allowed: {', '.join(sorted(allowed))})")

    def need(self, table: dict, key: str, where: str = "") -> Any:
        if key not in table:
            raise self.fail(f"{where}{key}", "missing")
        return table[key]

    def string(self, value: Any, field: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(value, str):
            raise self.fail(field, f"expected a string, got {tname(value)}")
        if choices is not None and value not in choices:
            raise self.fail(field, f"{value!r} is not one of {', '.join(choices)}")
        return value

    def number(self, value: Any, field: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(field, f"expected a number, got {tname(value)}")
        if not math.isfinite(value):
            raise self.fail(field, "not finite")
        return float(value)

    def integer(self, value: Any, field: str, low: int = 1, high: int = 10**7) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(field, f"expected an integer, got {tname(value)}")
        if not low <= value <= high:
            raise self.fail(field, f"{value} is outside [{low}, {high}]")
        return value

    def expr(self, value: Any, field: str, names: set[str]) -> Expr:
        if isinstance(value, bool) or not isinstance(value, int | float | str):
            raise self.fail(field, f"expected a number or an expression string, got {tname(value)}")
        try:
            unknown = names_in(value) - names
            if unknown:
                raise self.fail(field, f"unknown parameter {sorted(unknown)[0]!r}")
            # Evaluate once at the middle of the ranges: catches syntax and forbidden constructs.
            evaluate(value, dict.fromkeys(names, 0.05))
        except ExpressionError as e:
            raise self.fail(field, str(e)) from None
        return float(value) if not isinstance(value, str) else value

    def vec(self, value: Any, field: str, names: set[str], n: int = 3) -> tuple:
        if not isinstance(value, list) or len(value) != n:
            raise self.fail(field, f"expected a list of {n} numbers or expressions")
        return tuple(self.expr(v, f"{field}[{i}]", names) for i, v in enumerate(value))

    def range_(self, value: Any, field: str) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(field, "expected a range [low, high]")
        lo, hi = self.number(value[0], f"{field}[0]"), self.number(value[1], f"{field}[1]")
        if lo > hi:
            raise self.fail(field, f"inverted range [{lo}, {hi}]")
        return lo, hi


def tname(v: Any) -> str:
    return {dict: "a table", list: "a list", str: "a string", bool: "a boolean"}.get(
        type(v), type(v).__name__
    )


def content_digest(data: dict) -> str:
    """SHA-256 of a parsed TOML table as canonical JSON: comments, key order and formatting
    of the file do not change it (it is recorded in official files), every value does."""
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":"), default=str,
                                     ensure_ascii=True).encode()).hexdigest()


def read_toml(path: Path) -> tuple[dict, str]:
    """The parsed file and its content digest."""
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise DefinitionError(str(path), "file", f"cannot read: {e.strerror}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
        return data, content_digest(data)
    except UnicodeDecodeError:
        raise DefinitionError(str(path), "file", "not UTF-8 text") from None
    except tomllib.TOMLDecodeError as e:
        raise DefinitionError(str(path), "file", f"not valid TOML ({e})") from None
