"""pybullet, imported once without its "pybullet build time" banner on the terminal."""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager


def _flush_c_stdio() -> None:
    """fflush(NULL): C's printf to a pipe waits in its buffer, and would reach the terminal after
    the descriptors are restored (the EGL plugin's "ven = ..." line under --quiet did)."""
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library to ask: nothing of it is buffered here
        pass


@contextmanager
def quiet():
    """Silence what C code prints on stdout and stderr (pybullet's banner, the EGL plugin)."""
    sys.stdout.flush()
    sys.stderr.flush()
    _flush_c_stdio()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        _flush_c_stdio()  # what the C code printed goes to /dev/null, not later to the terminal
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def _import_quietly():
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    with quiet():
        import pybullet
    return pybullet


pb = _import_quietly()
