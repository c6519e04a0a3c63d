"""The official splits (splits/*.toml) and the seeding rule that makes every scene independent.

Scene `index` of subset `subset` of split `split` with seed `seed` draws every random number
from its own generator, ``Generator(PCG64(SeedSequence([split code, seed, subset code,
index])))``, so scenes can be made alone, in any order, by any worker.
"""

from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from graspme_bench.errors import DefinitionError, GraspmeError
from graspme_bench.objects.catalog import default_catalog
from graspme_bench.resources import data_dir
from graspme_bench.specs.objects import ObjectDef
from graspme_bench.specs.split import SplitSpec, load_split_spec

SPLITS = ("simple", "complex", "part", "unseen")
OFFICIAL_SEED = 0  # the official benchmark is --seed 0


def split_names() -> list[str]:
    return sorted(p.stem for p in data_dir("splits").glob("*.toml"))


@lru_cache(maxsize=16)
def get_split(name: str) -> SplitSpec:
    """The split spec `name`, checked against the object catalog."""
    names = split_names()
    if name not in names:
        raise GraspmeError(f"unknown split {name!r}; known: {', '.join(names)}")
    spec = load_split_spec(data_dir("splits") / f"{name}.toml")
    cat = default_catalog()
    for obj in spec.objects:
        if obj not in cat:
            raise DefinitionError(spec.source, "objects", f"unknown object type {obj!r}")
        if cat[obj].num_keypoints > spec.num_keypoints:
            raise DefinitionError(spec.source, "num_keypoints",
                                  f"{obj} has {cat[obj].num_keypoints} keypoints, more than K")
    return spec


def split_objects(spec: SplitSpec) -> list[ObjectDef]:
    cat = default_catalog()
    return [cat[o] for o in spec.objects]


def _code(text: str) -> int:
    """A stable 64-bit number for a name (Python's hash() changes between runs)."""
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little")


def seed_path(split: str, seed: int, subset: str, index: int) -> list[int]:
    """The entropy the scene's SeedSequence is built from (recorded in the index)."""
    if seed < 0 or index < 0:
        raise GraspmeError("seed and scene index must be >= 0")
    return [_code(split), int(seed), _code(subset), int(index)]


def scene_rng(split: str, seed: int, subset: str, index: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed_path(split, seed, subset, index))))


def lock_path(split: str) -> Path:
    """splits/<split>.lock: the digests of the official data (generate/lock.py makes it)."""
    return data_dir("splits") / f"{split}.lock"


def read_lock(split: str) -> dict | None:
    p = lock_path(split)
    return json.loads(p.read_bytes()) if p.exists() else None
