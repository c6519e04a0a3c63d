"""A small progress line on stderr: items done, rate and time left."""

from __future__ import annotations

import sys
import time


def _fmt(seconds: float) -> str:
    seconds = int(max(0, seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{s:02d}s"


# After this long, a planned rate is checked against the one measured in the run.
RECHECK_AFTER_S = 20.0
# A measured rate this many times off the planned one is said, once.
RECHECK_FACTOR = 1.5


class Progress:
    """`planned_rate` (items a second): the rate an up-front estimate used; when the run measures
    a rate far from it, one line says so with the time left at the measured rate, so that the
    estimate a user planned with is corrected by the run itself (a busy or a slower machine)."""

    def __init__(self, total: int, label: str, unit: str = "scenes", stream=None, enabled: bool = True,
                 planned_rate: float | None = None, clock=time.monotonic):
        self.total, self.label, self.unit = total, label, unit
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.done = 0
        self.clock = clock
        self.start = clock()
        self._last = 0.0
        self.planned_rate = planned_rate
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def update(self, n: int = 1) -> None:
        self.done += n
        now = self.clock()
        if self.enabled and self.planned_rate and now - self.start >= RECHECK_AFTER_S:
            self._recheck(now)
        if self.enabled and (self.done >= self.total or now - self._last > (0.2 if self.tty else 10)):
            self._last = now
            self._print(now)

    def _recheck(self, now: float) -> None:
        planned, self.planned_rate = self.planned_rate, None  # said at most once
        rate = self.done / (now - self.start)
        if self.done >= self.total or rate <= 0 or max(rate / planned, planned / rate) <= RECHECK_FACTOR:
            return
        left = (self.total - self.done) / rate
        start = "\r\n" if self.tty else ""  # below a progress line being redrawn
        self.stream.write(f"{start}{self.label}: measured {rate:.2f} "
                          f"{self.unit}/s in this run, not the {planned:.2f} planned: about {_fmt(left)} "
                          f"left at the measured rate\n")
        self.stream.flush()

    def _print(self, now: float) -> None:
        elapsed = now - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else 0.0
        line = (f"{self.label}: {self.done}/{self.total} {self.unit}  {rate:.2f} {self.unit}/s  "
                f"{'elapsed ' + _fmt(elapsed) if self.done >= self.total else 'left ' + _fmt(left)}")
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        if self.tty and self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()
