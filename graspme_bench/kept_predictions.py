"""The predictions every leaderboard entry was scored on, kept beside it (leaderboard/predictions/).

An entry whose predictions are gone cannot be scored again, and every metric bump so far lost
the trained entries that way. So each entry (and each grasp planner's) keeps the exact bytes
that were scored, gzip-compressed, as `predictions/<predictions_sha256>.json.gz`: the name is the
digest of the decompressed file, so an entry finds its file from its own `predictions_sha256`
and two entries scored on the same file share it. The compression is deterministic (no file
name or time in the gzip header), so the same predictions give the same committed bytes.

The built-in baselines (oracle, random, axis, the depth planner) say how to make their
predictions again (`reproduce`) and keep none: `leaderboard check --rescore` and `leaderboard
rescore` make them again.
"""

from __future__ import annotations

import gzip
import hashlib
import io
import zlib
from pathlib import Path

from graspme_bench.errors import GraspmeError
from graspme_bench.io import write_bytes_atomic

FOLDER = "predictions"
# A kept file is read whole into memory; the scorer's own default limit on a predictions file
MAX_BYTES = 512 * 1024 * 1024
_HEX = set("0123456789abcdef")


def kept_path(root: Path, sha256: str) -> Path:
    """Where the predictions of digest `sha256` are kept under the leaderboard folder `root`."""
    if not (isinstance(sha256, str) and len(sha256) == 64 and set(sha256) <= _HEX):
        raise GraspmeError(f"predictions_sha256 {str(sha256)[:80]!r} is not a SHA-256 (64 hex digits)")
    return Path(root) / FOLDER / f"{sha256}.json.gz"


def compress(data: bytes) -> bytes:
    """gzip at level 9 with no name and time 0 in its header: the same bytes every time."""
    return gzip.compress(data, compresslevel=9, mtime=0)


def keep(root: Path, data: bytes) -> Path:
    """Keep the predictions `data` (the exact bytes that were scored) under `root`; returns its path."""
    path = kept_path(root, hashlib.sha256(data).hexdigest())
    if not path.exists():
        write_bytes_atomic(path, compress(data))
    return path


def read_kept(root: Path, sha256: str) -> bytes:
    """The kept predictions of digest `sha256`, checked: their SHA-256 must be `sha256`. Raises
    GraspmeError with one line if the file is missing, not gzip, larger than MAX_BYTES
    decompressed, or holds other bytes."""
    path = kept_path(root, sha256)
    if not path.is_file():
        raise GraspmeError(f"its predictions are not kept ({path.relative_to(Path(root).parent)} is "
                           f"missing): an entry must keep the predictions it was scored on")
    try:
        raw = path.read_bytes()
        if raw[:2] != b"\x1f\x8b":
            raise OSError("no gzip header")
        with gzip.GzipFile(fileobj=io.BytesIO(raw)) as f:
            data = f.read(MAX_BYTES + 1)
    except (OSError, EOFError, zlib.error) as e:
        raise GraspmeError(f"its kept predictions {path.name} are not a readable gzip file: {e}") from None
    if len(data) > MAX_BYTES:
        raise GraspmeError(f"its kept predictions {path.name} decompress to more than "
                           f"{MAX_BYTES // 2**20} MB")
    if hashlib.sha256(data).hexdigest() != sha256:
        raise GraspmeError(f"its kept predictions {path.name} hold other bytes than the ones scored "
                           f"(their SHA-256 is not the entry's predictions_sha256)")
    return data


def kept_problems(root: Path, entry: dict) -> list[str]:
    """Why `entry`'s predictions are not properly kept ([] when they are, or when the entry is a
    built-in baseline's, which `reproduce` makes again)."""
    if "reproduce" in entry:
        return []
    try:
        read_kept(root, entry.get("predictions_sha256"))
    except GraspmeError as e:
        return [str(e)]
    return []
