"""`graspme-bench generate`: a split's scenes, in shards, on worker processes (executors.py), resumable.

Layout and guarantees (docs/FORMAT.md):
- every file is written to a temporary name and renamed, so a final name holds a whole file;
- a shard's records are kept in DIR/<subset>/.shards/ until the subset is merged, so a killed
  run, started again with the same arguments, makes only the missing shards and ends with the
  same bytes as an uninterrupted run; the merge then removes .shards/;
- DIR/dataset.json fixes the dataset's identity (split, seed, image size, renderer, spec
  digest); a run with other arguments is refused, and DIR/.lock keeps two runs apart.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from graspme_bench import __version__
from graspme_bench.annotate import categories
from graspme_bench.dataset.layout import (
    ANNOTATIONS,
    DATASET_FILE,
    FILES,
    LOCK_FILE,
    MERGED,
    OBJECTS_INDEX,
    SHARDS,
    DamagedDataset,
    damaged_files,
    read_annotations,
    repair_hint,
    scene_digests,
)
from graspme_bench.dataset.writer import read_index, read_subset_records, write_subset
from graspme_bench.errors import GraspmeError
from graspme_bench.generate.executors import run_shards
from graspme_bench.generate.request import (
    SCENES_PER_SECOND_PER_CORE,
    SHARD_SIZE,
    Request,
    scenes_of,
    validate,
)
from graspme_bench.generate.scene import DEPTH_SCALE_MM, Timings
from graspme_bench.generate.worker import _simulator, environment
from graspme_bench.io import dumps, write_bytes_atomic
from graspme_bench.progress import Progress
from graspme_bench.specs.registry import get_split, split_objects

_log = logging.getLogger(__name__)

IDENTITY = ("split", "seed", "image_size", "renderer", "benchmark_version", "split_spec_sha256")


def dataset_identity(req: Request) -> dict:
    spec = get_split(req.split)
    return {
        "format": "graspme-bench dataset", "format_version": 1,
        "benchmark_version": spec.benchmark_version, "split": spec.name, "seed": req.seed,
        "image_size": req.image_size or spec.image_size, "renderer": req.renderer,
        "split_spec_sha256": spec.digest,
        "object_defs_sha256": {d.name: d.digest for d in split_objects(spec)},
        "num_keypoints": spec.num_keypoints, "oks_sigma": spec.oks_sigma,
        "depth_scale_mm": DEPTH_SCALE_MM, "package_version": __version__,
        **{k: v for k, v in environment().items() if k.endswith("_version")},
    }


@contextmanager
def dataset_lock(out: Path) -> Iterator[None]:
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(out / LOCK_FILE, os.O_CREAT | os.O_RDWR, 0o644)
    except OSError as e:
        raise GraspmeError(f"cannot write to {out}: {e.strerror}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise GraspmeError(f"another graspme-bench generate is writing {out}; wait for it to end") from None
    try:
        yield
    finally:
        try:
            os.unlink(out / LOCK_FILE)
        except OSError:
            pass
        os.close(fd)


def _remove_temporaries(out: Path) -> None:
    """Temporary files a killed run left behind (never under a final name)."""
    for p in out.rglob(".*.tmp"):
        p.unlink(missing_ok=True)


def _check_identity(out: Path, ident: dict) -> dict:
    path = out / DATASET_FILE
    if path.exists():
        try:
            meta = json.loads(path.read_bytes())
        except (OSError, ValueError):
            raise GraspmeError(f"{path} is not a graspme-bench dataset.json") from None
        for k in IDENTITY:
            if meta.get(k) != ident[k]:
                raise GraspmeError(f"{out} holds a dataset made with {k}={meta.get(k)!r}, not "
                                   f"{ident[k]!r}; choose another output folder")
        meta.update({k: v for k, v in ident.items() if k != "subsets"})
        return meta
    if any(out.iterdir()) and not all(p.name == LOCK_FILE for p in out.iterdir()):
        raise GraspmeError(f"{out} is not empty and holds no dataset.json; choose another output folder")
    meta = {**ident, "subsets": {}}
    write_bytes_atomic(path, dumps(meta))
    return meta


def _damage_seen_cheaply(sdir: Path, have: int) -> str | None:
    """What a rerun can see wrong with a merged subset without hashing its images: its merged
    files unreadable or ill-formed (annotations.json cut short, say), the index not of `have`
    scenes, a scene's COCO entries not their recorded digest, a listed file missing or empty. None
    when it looks whole (`verify` also hashes every image)."""
    try:
        rows = read_index(sdir)
        coco = read_annotations(sdir)
        read_index(sdir, OBJECTS_INDEX)
    except DamagedDataset as e:
        return str(e).removesuffix(repair_hint(sdir))
    if [r["index"] for r in rows] != list(range(have)) or len(coco["images"]) != have:
        return f"{sdir}'s index or annotations.json does not hold scenes 0..{have - 1}"
    digests = scene_digests(sdir, coco, rows)
    edited = [r["index"] for r in rows
              if digests.get(r["index"], {}).get("annotations") != r["annotations_sha256"]]
    if edited:
        return (f"the COCO entries of {len(edited)} scene(s) differ from the index's digests "
                f"(scene {edited[0]})")
    for r in rows:
        for k in FILES:
            f = sdir / r[f"{k}_file"]
            if not f.is_file() or f.stat().st_size == 0:
                return f"{f} is missing or empty"
    return None


def _repair(req: Request, subset: str, sdir: Path, have: int, image_size: int,
            log: Callable[[str], None], cats: list[dict], info: dict) -> int:
    """Make again the scenes whose files are missing or differ from the index's digests, and
    those whose COCO entries differ from the digest the index records (what `verify` reports as
    changed annotations): their records replace the merged files' ones. An unreadable or
    ill-formed index or annotations file means the whole subset is made again (returns 0)."""
    try:
        rows = read_index(sdir)
        coco = read_annotations(sdir)
        read_index(sdir, OBJECTS_INDEX)
        if len(rows) != have or [r["index"] for r in rows] != list(range(have)):
            raise DamagedDataset("index length")
    except DamagedDataset:  # truncated or corrupted merged files: they are rebuilt from scratch
        log(f"{req.split}/{subset}: the index or annotations.json is damaged; making the subset again")
        for name in MERGED:
            (sdir / name).unlink(missing_ok=True)
        return 0
    digests = scene_digests(sdir, coco, rows)
    edited = {r["index"] for r in rows
              if digests.get(r["index"], {}).get("annotations") != r["annotations_sha256"]}
    bad = sorted({i for i, _, _ in damaged_files(sdir, rows)} | edited)
    if not bad:
        log(f"{req.split}/{subset}: all {have} scenes match the index")
        return have
    log(f"{req.split}/{subset}: {len(bad)} damaged scene(s), making them again: {bad[:10]}")
    by_index = {r["index"]: r for r in rows}
    remade: dict[int, dict] = {}

    def check(indices, result):
        for rec in result[0]:
            r = by_index[rec["index"]]
            if any(rec["scene"][f"{k}_sha256"] != r[f"{k}_sha256"] for k in FILES) or \
                    rec["scene"]["annotations_sha256"] != r["annotations_sha256"]:
                raise GraspmeError(f"scene {rec['index']} of {sdir} does not regenerate to the bytes its "
                                   f"index records (another pybullet or platform?); see graspme-bench verify")
            remade[rec["index"]] = rec

    run_shards(req, subset, [bad[i:i + SHARD_SIZE] for i in range(0, len(bad), SHARD_SIZE)], str(sdir),
               image_size, check, log)
    if edited:  # the merged files again, with the remade scenes' records in place of theirs
        kept = {r["index"]: r for r in read_subset_records(sdir) if r["index"] not in remade}
        records = [remade.get(i) or kept[i] for i in range(have)]
        write_subset(sdir, records, cats, {**info, "subset": subset})
    return have


def _shard_name(indices: list[int]) -> str:
    return f"shard-{indices[0]:06d}-{indices[-1]:06d}.json"


def _covered(shard_dir: Path) -> dict[int, Path]:
    """Scene index -> the shard file that holds its record."""
    out = {}
    if shard_dir.is_dir():
        for p in sorted(shard_dir.glob("shard-*.json")):
            try:
                lo, hi = (int(x) for x in p.stem.split("-")[1:3])
            except ValueError:
                continue
            for i in range(lo, hi + 1):
                out[i] = p
    return out


def generate(req: Request, progress: bool = False, log: Callable[[str], None] = _log.info,
             on_shard: Callable[[list[dict], Timings], None] | None = None) -> dict:
    """Make (or complete) the requested subsets in req.out. Returns dataset.json's content."""
    validate(req)
    if req.renderer == "egl":  # refuse here, clearly, rather than in every worker
        _simulator("egl")
    spec = get_split(req.split)
    objects = split_objects(spec)
    image_size = req.image_size or spec.image_size
    ident = dataset_identity(req)
    subsets = list(req.subsets) or [s for s, _ in spec.subsets]
    with dataset_lock(req.out):
        _remove_temporaries(req.out)
        meta = _check_identity(req.out, ident)
        info = {k: ident[k] for k in ("benchmark_version", "package_version", "split", "seed",
                                      "image_size", "renderer", "pybullet_version", "split_spec_sha256")}
        cats = categories(objects, spec.num_keypoints)
        for subset in subsets:
            n = scenes_of(req, subset) or spec.subset_size(subset)
            sdir = req.out / subset
            have = int(meta["subsets"].get(subset, 0)) if (sdir / ANNOTATIONS).exists() else 0
            if req.repair and have:
                have = _repair(req, subset, sdir, have, image_size, log, cats, info)
            elif have and (damage := _damage_seen_cheaply(sdir, have)):
                raise GraspmeError(f"{spec.name}/{subset} is damaged: {damage}; run the same command with "
                                   f"--repair to make the damaged scenes again")
            if have >= n:
                log(f"{spec.name}/{subset}: complete ({have} scenes), nothing to do")
                continue
            shard_dir = sdir / SHARDS
            covered = _covered(shard_dir)
            missing = [i for i in range(have, n) if i not in covered]
            if covered and missing != list(range(have, n)):
                log(f"{spec.name}/{subset}: resuming, {n - have - len(missing)} of {n - have} scenes done")
            # Enough shards to keep every worker busy; the bytes do not depend on the cut.
            size = req.shard_size or max(1, min(SHARD_SIZE, -(-len(missing) // (8 * req.workers))))
            shards = [missing[k:k + size] for k in range(0, len(missing), size)]
            bar = Progress(len(missing), f"{spec.name}/{subset}", enabled=progress,
                           planned_rate=SCENES_PER_SECOND_PER_CORE * req.workers)
            shard_dir.mkdir(parents=True, exist_ok=True)

            def finish(indices, result, shard_dir=shard_dir, bar=bar):
                records, timings = result
                write_bytes_atomic(shard_dir / _shard_name(indices), dumps({"records": records}))
                if on_shard:
                    on_shard(records, timings)
                bar.update(len(indices))

            run_shards(req, subset, shards, str(sdir), image_size, finish, log)
            # Merge: earlier scenes from the merged files, the rest from the shard records,
            # always read back from disk so that a fresh and a resumed run take the same path.
            records = [r for r in read_subset_records(sdir) if r["index"] < have] if have else []
            seen = set()
            for i, path in sorted(_covered(shard_dir).items()):
                if have <= i < n and path not in seen:
                    seen.add(path)
                    records += [r for r in json.loads(path.read_bytes())["records"] if have <= r["index"] < n]
            write_subset(sdir, records, cats, {**info, "subset": subset})
            meta["subsets"][subset] = n
            meta["subsets"] = dict(sorted(meta["subsets"].items()))
            write_bytes_atomic(req.out / DATASET_FILE, dumps(meta))
            shutil.rmtree(shard_dir, ignore_errors=True)
            log(f"{spec.name}/{subset}: {n} scenes in {sdir}")
        return meta
