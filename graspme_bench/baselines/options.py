"""Options a baseline plugin declares: name, type, default, help (and a range or choices).

One declaration serves every caller: `baseline run NAME --help` and `baseline list` show it,
the CLI builds NAME's flags from it (name `max_detections` -> `--max-detections`), and
`resolve` checks what a caller gives against it, fills in the defaults, and says "did you
mean" for a misspelt name. A plugin therefore never repeats its defaults.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from graspme_bench.errors import OptionError

TYPES = (str, int, float, bool, Path)


@dataclass(frozen=True)
class Option:
    name: str  # a Python identifier; the CLI flag is --name-with-dashes
    type: type = str  # str, int, float, bool (a flag) or Path
    default: Any = None
    help: str = ""
    required: bool = False
    min: float | None = None
    max: float | None = None
    choices: tuple[str, ...] | None = None

    def __post_init__(self):
        if not self.name.isidentifier():
            raise OptionError(f"option name {self.name!r} is not an identifier")
        if self.type not in TYPES:
            raise OptionError(f"option {self.name}: type must be one of str, int, float, bool, Path")

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    def check(self, value: Any, who: str) -> Any:
        """`value` as this option's type, within its range and choices."""
        if value is None:
            return None
        where = f"{who}: option {self.name}"
        try:
            if self.type is bool:
                if not isinstance(value, bool):
                    raise TypeError
                v = value
            elif self.type is int:
                if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                    raise TypeError
                v = int(value)
            elif self.type is float:
                if isinstance(value, bool):
                    raise TypeError
                v = float(value)
            else:
                v = self.type(value)
        except (TypeError, ValueError):
            raise OptionError(f"{where} takes {self.type.__name__}, not {value!r}") from None
        if self.min is not None and v < self.min or self.max is not None and v > self.max:
            raise OptionError(f"{where} must lie in [{self.min}, {self.max}], got {v}")
        if self.choices is not None and v not in self.choices:
            raise OptionError(f"{where} is one of {', '.join(self.choices)}, not {v!r}")
        return v


def did_you_mean(name: str, known) -> str:
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def resolve(declared: tuple[Option, ...], given: dict | None, who: str) -> dict:
    """The options of a call: every declared one, given or defaulted, checked; unknown names and
    missing required ones refused."""
    given = dict(given or {})
    by_name = {o.name: o for o in declared}
    for name in given:
        if name not in by_name:
            known = ", ".join(by_name) or "none"
            raise OptionError(f"{who} has no option {name!r}{did_you_mean(name, by_name)}; "
                              f"its options: {known}")
    out = {}
    for o in declared:
        v = o.check(given.get(o.name), who)
        if v is None:
            if o.required:
                raise OptionError(f"{who} needs the option {o.name} ({o.flag}): {o.help}")
            v = o.default
        out[o.name] = v
    return out


def describe(declared: tuple[Option, ...]) -> list[str]:
    """One line an option, for `baseline list`."""
    lines = []
    for o in declared:
        default = " (required)" if o.required else ("" if o.default is None else f" (default {o.default})")
        lines.append(f"{o.flag} {o.type.__name__.upper() if o.type is not bool else ''}".rstrip()
                     + f"{default}: {o.help}")
    return lines
