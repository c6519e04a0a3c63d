"""Atomic file writing: a final name only ever holds a complete file."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from graspme_bench.errors import GraspmeError


def write_atomic(path: str | Path, write: Callable[[BinaryIO], object], durable: bool = True) -> None:
    """Write through `write(file)` into a temporary file beside `path`, then rename it.
    A failure (full disk, no permission, a killed process) leaves no file under the final name.
    `durable` also flushes it to the disk before the rename (survives a power cut)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            if durable:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        _discard(tmp)
        raise GraspmeError(f"cannot write {path}: {e.strerror or e}") from None
    except BaseException:
        _discard(tmp)
        raise


def _discard(tmp: Path) -> None:
    try:
        tmp.unlink(missing_ok=True)
    except OSError:  # its folder may be what failed
        pass


def write_bytes_atomic(path: str | Path, data: bytes, durable: bool = True) -> None:
    write_atomic(path, lambda f: f.write(data), durable)


def write_json_atomic(path: str | Path, obj, sort_keys: bool = False) -> None:
    """Indented JSON for files people read and commit (locks, leaderboard entries)."""
    write_bytes_atomic(path, json.dumps(obj, indent=1, sort_keys=sort_keys).encode() + b"\n")


def dumps(obj) -> bytes:
    """Canonical JSON: fixed key order as built, no spaces, no NaN."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def same_json(a, b) -> bool:
    """Whether two parsed JSON values are the same text: Python's == takes false for 0 and 2.0
    for 2, which an untrusted file must not pass off as the official values."""
    try:
        return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    except (TypeError, ValueError):
        return False
