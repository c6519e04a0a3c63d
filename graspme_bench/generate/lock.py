"""The lock of the official data: SHA-256 of every file of the first scenes of each official
subset (seed 0, 512 px, TinyRenderer), and of a few scenes spread over the rest of it (the
middle and the last: a bug that depends on the index or the subset shows there), committed as
splits/<split>.lock.

`graspme-bench lock` writes it; `verify` and the test suite compare fresh generation with it,
so a change of renderer, dependency or code that alters the official bytes cannot go
unnoticed. A change that is meant to alter them is a new benchmark version (splits/*.toml).
Each entry also keeps the scene's COCO entries (`coco`, canonical JSON with the masks' RLE as
digests), so that a difference is named down to its field and both values, and the lock
records the environment it was made in.
"""

from __future__ import annotations

import logging
import tempfile
from collections.abc import Callable
from pathlib import Path

from graspme_bench.dataset.layout import FILES, annotation_digest, annotation_fields
from graspme_bench.generate.executors import run_shards
from graspme_bench.generate.request import SHARD_SIZE, Request
from graspme_bench.generate.worker import environment
from graspme_bench.io import dumps, write_json_atomic
from graspme_bench.specs.registry import OFFICIAL_SEED, get_split, lock_path

LOCK_SCENES = 20
_log = logging.getLogger(__name__)


def lock_indices(size: int, scenes: int = LOCK_SCENES) -> list[int]:
    """The scenes a lock covers in a subset of `size`: the first `scenes`, the middle, the last."""
    return sorted(set(range(min(scenes, size))) | {size // 2, size - 1})


def lock_entry(record: dict) -> dict:
    """What a lock keeps of one made scene (a worker's record): its digests and COCO entries."""
    return {**{k: record["scene"][f"{k}_sha256"] for k in FILES},
            "annotations": annotation_digest(record["image"], record["annotations"]),
            "coco": dumps(annotation_fields(record["image"], record["annotations"])).decode()}


def make_lock(split: str, scenes: int = LOCK_SCENES, workers: int = 2,
              log: Callable[[str], None] = _log.info) -> dict:
    """The lock of `split`, made here: each subset's lock_indices generated with the official
    settings by the same worker as generate (in a temporary folder)."""
    spec = get_split(split)
    lock = {"split": split, "benchmark_version": spec.benchmark_version, "seed": OFFICIAL_SEED,
            "image_size": spec.image_size, "renderer": "tiny", "split_spec_sha256": spec.digest,
            "scenes_per_subset": scenes, "environment": environment(), "subsets": {}}
    req = Request(split=split, seed=OFFICIAL_SEED, out=Path("."), workers=workers)
    for subset, size in spec.subsets:
        got: dict[int, dict] = {}

        def keep(indices, result, got=got):
            for r in result[0]:
                got[r["index"]] = lock_entry(r)

        indices = lock_indices(size, scenes)
        shards = [indices[i:i + SHARD_SIZE] for i in range(0, len(indices), SHARD_SIZE)]
        log(f"{split}/{subset}: {len(indices)} scenes")
        with tempfile.TemporaryDirectory() as tmp:
            run_shards(req, subset, shards, tmp, spec.image_size, keep, log)
        lock["subsets"][subset] = [{"index": i, **got[i]} for i in indices]
    return lock


def write_lock(split: str, lock: dict, path: Path | None = None) -> Path:
    path = path or lock_path(split)
    write_json_atomic(path, lock)
    return path
