"""The lock of the official data: SHA-256 of every file of the first scenes of each official
subset (seed 0, 512 px, TinyRenderer), and of a few scenes spread over the rest of it (the
middle and the last: a bug that depends on the index or the subset shows there), committed as
splits/<split>.lock.

`graspme-bench lock` writes it; `verify` and the test suite compare fresh generation with it,
so a change of renderer, dependency or code that alters the official bytes cannot go
unnoticed. A change that is meant to alter them is a new benchmark version (splits/*.toml).
"""

from __future__ import annotations

import hashlib
import json
import tempfile
from collections.abc import Callable
from pathlib import Path

import pyarrow.parquet as pq

from graspme_bench.dataset.writer import dumps
from graspme_bench.errors import GraspmeError
from graspme_bench.io import write_json_atomic
from graspme_bench.resources import data_dir
from graspme_bench.splits import get_split

LOCK_SCENES = 20
OFFICIAL_SEED = 0
FILES = ("rgb", "depth", "segmentation")


def annotation_digest(image: dict, annotations: list[dict]) -> str:
    """SHA-256 of a scene's COCO entries (its image entry and its annotations, canonical JSON)."""
    return hashlib.sha256(dumps({"image": image, "annotations": annotations})).hexdigest()


def scene_digests(subset_dir: Path, coco: dict | None = None,
                  rows: list[dict] | None = None) -> dict[int, dict[str, str]]:
    """Per scene index: the SHA-256 of its three PNGs (from the index) and of its COCO entries.
    `coco` and `rows` (annotations.json, scenes.parquet) are read unless given."""
    if coco is None:
        coco = json.loads((subset_dir / "annotations.json").read_bytes())
    if rows is None:
        rows = pq.read_table(subset_dir / "scenes.parquet").to_pylist()
    by_image: dict[int, list] = {}
    for a in coco["annotations"]:
        by_image.setdefault(a["image_id"], []).append(a)
    rows = {r["index"]: r for r in rows}
    return {im["id"]: {**{k: rows[im["id"]][f"{k}_sha256"] for k in FILES},
                       "annotations": annotation_digest(im, by_image.get(im["id"], []))}
            for im in coco["images"]}


def lock_path(split: str) -> Path:
    return data_dir("splits") / f"{split}.lock"


def read_lock(split: str) -> dict | None:
    p = lock_path(split)
    return json.loads(p.read_bytes()) if p.exists() else None


def make_lock(split: str, scenes: int = LOCK_SCENES, workers: int = 2,
              log: Callable[[str], None] = print) -> dict:
    from graspme_bench.generate import Request, generate, run_shard

    spec = get_split(split)
    lock = {"split": split, "benchmark_version": spec.benchmark_version, "seed": OFFICIAL_SEED,
            "image_size": spec.image_size, "renderer": "tiny", "split_spec_sha256": spec.digest,
            "scenes_per_subset": scenes, "subsets": {}}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        generate(Request(split=split, seed=OFFICIAL_SEED, out=out, scenes=scenes, workers=workers),
                 log=log)
        for subset, size in spec.subsets:
            d = scene_digests(out / subset)
            entries = [{"index": i, **d[i]} for i in sorted(d)]
            spread = sorted({size // 2, size - 1} - set(d))
            records, _ = run_shard(split, OFFICIAL_SEED, subset, spread, None, spec.image_size)
            for r in records:
                entries.append({"index": r["index"], **{k: r["scene"][f"{k}_sha256"] for k in FILES},
                                "annotations": annotation_digest(r["image"], r["annotations"])})
            lock["subsets"][subset] = entries
    return lock


def write_lock(split: str, lock: dict, path: Path | None = None) -> Path:
    path = path or lock_path(split)
    write_json_atomic(path, lock)
    return path


def check_lock_identity(lock: dict, split: str) -> None:
    spec = get_split(split)
    if lock["split_spec_sha256"] != spec.digest:
        raise GraspmeError(f"splits/{split}.lock was made from another splits/{split}.toml; "
                           f"run graspme-bench lock (and bump benchmark_version if the bytes change)")
