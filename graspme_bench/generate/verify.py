"""`graspme-bench verify DIR`: is a generated dataset whole, official, and reproducible here?

1. Integrity: every file the index lists is present with its recorded SHA-256, nothing else is
   in the folder, and annotations.json agrees with the index.
2. Official data: if DIR is an official split (seed 0, 512 px, TinyRenderer, the shipped spec),
   the scenes the lock covers must match it.
3. Reproducibility: N sampled scenes are generated again here and must match byte for byte.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from graspme_bench.dataset.layout import (
    ANNOTATIONS,
    DATASET_FILE,
    FILES,
    LOCK_FILE,
    MERGED,
    OBJECTS_INDEX,
    DamagedDataset,
    annotation_digest,
    annotation_fields,
    damaged_files,
    first_difference,
    image_id,
    incomplete,
    read_annotations,
    scene_digests,
    scene_index,
)
from graspme_bench.dataset.writer import read_index
from graspme_bench.errors import GraspmeError
from graspme_bench.generate.worker import environment, run_shard
from graspme_bench.specs.registry import OFFICIAL_SEED, read_lock


@dataclass
class VerifyReport:
    problems: list[str] = field(default_factory=list)
    lines: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def _lock_held(path: Path) -> bool:
    """Whether a running generate holds the dataset's lock file (run.py dataset_lock)."""
    import fcntl
    import os

    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # closing releases a lock taken here
    return False


def verify(root: Path, sample: int = 3, seed: int = 0,
           log: Callable[[str], None] = lambda m: None) -> VerifyReport:
    root = Path(root)
    rep = VerifyReport()
    if _lock_held(root / LOCK_FILE):
        raise GraspmeError(f"a graspme-bench generate is writing {root} now (it holds {LOCK_FILE}): verify "
                           f"it when that run has ended")
    _subset_coco.cache_clear()  # the files may have changed since the last call
    try:
        meta = json.loads((root / DATASET_FILE).read_bytes())
    except (OSError, ValueError):
        raise GraspmeError(f"{root} has no readable dataset.json: not a dataset made by generate") from None
    subsets = meta.get("subsets", {})
    expected_top = {DATASET_FILE, *subsets}
    for p in sorted(root.iterdir()):
        if p.name == LOCK_FILE:  # not held (checked above): left by a generate that was killed
            rep.problems.append(f"{p}: left by a generate that was stopped; run it again with the same "
                                f"arguments to complete the dataset (it resumes and removes the lock)")
        elif p.name not in expected_top:
            rep.problems.append(incomplete(p) or f"extra file: {p}")
    digests: dict[str, dict[int, dict]] = {}
    for subset, n in subsets.items():
        d = _check_subset(root / subset, subset, n, rep)
        if d is not None:
            digests[subset] = d

    _check_environment(meta, rep)
    _check_official(root, meta, digests, rep)
    _check_reproducible(root, meta, digests, sample, seed, rep, log)
    return rep


def _check_subset(sdir: Path, subset: str, n: int, rep: VerifyReport) -> dict | None:
    """Integrity of one subset folder (its files against its index, the index against
    annotations.json); its scene digests, or None when its index cannot be read."""
    missing = [m for m in MERGED if not (sdir / m).is_file()]
    if missing:
        rep.problems.extend(f"missing file: {sdir / m}" for m in missing)
        return None
    try:
        rows = read_index(sdir)
        coco = read_annotations(sdir)
        read_index(sdir, OBJECTS_INDEX)
    except DamagedDataset as e:  # a truncated or corrupted merged file, or one of another shape
        # (its hint names verify itself: here only the repair is news)
        rep.problems.append(str(e).replace(f"`graspme-bench verify {sdir.parent}` says more, and ", ""))
        return None
    listed = set(MERGED) | {r[f"{k}_file"] for r in rows for k in FILES}
    damaged = damaged_files(sdir, rows)
    for _, f, what in damaged:
        rep.problems.append(f"missing file: {f}" if what == "missing" else
                            f"changed file: {f} (SHA-256 differs from the index)")
    for f in sorted(p for p in sdir.rglob("*") if p.is_file()):
        if str(f.relative_to(sdir)) not in listed:
            rep.problems.append(f"extra file: {f}")
    ids = [im["id"] for im in coco["images"]]
    if ids != [image_id(subset, i) for i in range(n)] or [r["index"] for r in rows] != list(range(n)):
        rep.problems.append(f"{sdir}: the index and annotations.json do not hold scenes 0..{n - 1} "
                            f"(image ids {image_id(subset, 0)}..{image_id(subset, n - 1)})")
    per_image: dict[int, int] = {}
    for a in coco["annotations"]:
        per_image[a["image_id"]] = per_image.get(a["image_id"], 0) + 1
    if any(per_image.get(r["image_id"], 0) != r["num_annotations"] for r in rows):
        rep.problems.append(f"{sdir / ANNOTATIONS}: annotation counts disagree with the index")
    digests = scene_digests(sdir, coco, rows)
    edited = [r["index"] for r in rows if "annotations_sha256" in r
              and digests.get(r["index"], {}).get("annotations") != r["annotations_sha256"]]
    for i in edited[:20]:
        rep.problems.append(f"changed annotations: {sdir / ANNOTATIONS} scene {i:06d} (its COCO entries "
                            f"differ from the digest the index records)")
    if len(edited) > 20:
        rep.problems.append(f"changed annotations: {len(edited) - 20} more scenes of {sdir / ANNOTATIONS}")
    rep.lines.append(f"integrity {subset}: {n} scenes checked (each its RGB, depth and segmentation PNG "
                     f"and its annotations), "
                     f"{'ok' if not (damaged or edited) else f'{len(damaged) + len(edited)} bad'}")
    return digests


def _check_environment(meta: dict, rep: VerifyReport) -> None:
    here = environment()
    keys = ("pybullet_version", "numpy_version", "zlib_version")
    diffs = [f"{k.replace('_version', '')} {meta[k]} there, {here[k]} here"
             for k in keys if k in meta and meta[k] != here[k]]
    if diffs:
        rep.lines.append("environment: differs from the one that made the data (" + "; ".join(diffs) +
                         "): regenerated bytes may differ (docs/RELIABILITY.md)")
    else:
        rep.lines.append(f"environment: same pybullet, numpy and zlib as the data was made with "
                         f"({here['machine']} here): regenerated bytes must be identical")


def _check_official(root: Path, meta: dict, digests: dict, rep: VerifyReport) -> None:
    split = meta.get("split")
    lock = read_lock(split) if split else None
    official = (lock is not None and meta.get("seed") == OFFICIAL_SEED and meta.get("renderer") == "tiny"
                and meta.get("image_size") == lock["image_size"]
                and meta.get("split_spec_sha256") == lock["split_spec_sha256"])
    if lock is None:
        rep.lines.append(f"official data: no splits/{split}.lock shipped; lock not applied")
        return
    if not official:
        rep.lines.append("official data: not an official split (seed 0, 512 px, tiny renderer, "
                         "shipped spec); lock not applied")
        return
    compared = 0
    for subset, entries in lock["subsets"].items():
        have = digests.get(subset, {})
        for e in entries:
            if e["index"] not in have:
                continue
            compared += 1
            for k in (*FILES, "annotations"):
                if have[e["index"]][k] != e[k]:
                    what = f"{root / subset} scene {e['index']:06d} {k}"
                    if k == "annotations" and "coco" in e:
                        what += _named_difference(json.loads(e["coco"]), "the lock", *_scene_coco(
                            root / subset, e["index"]), "here")
                    rep.problems.append(f"differs from the official lock: {what}")
    rep.lines.append(f"official data: {compared} scenes compared with splits/{split}.lock")
    if any("official lock" in p for p in rep.problems):
        env, here = lock.get("environment", {}), environment()
        same = [k for k in env if env[k] == here.get(k)]
        other = [f"{k} {env[k]} in the lock, {here.get(k)} here" for k in env if env[k] != here.get(k)]
        rep.lines.append("official data: the lock was made with " +
                         ("; ".join(other) + (f" (same {', '.join(same)})" if same else "")
                          if other else "the same libraries and CPU as here"))


@lru_cache(maxsize=2)
def _subset_coco(sdir: Path) -> dict:
    """A subset's annotations.json, read once in a verify however many of its scenes differ."""
    return read_annotations(sdir)


def _scene_coco(sdir: Path, index: int) -> tuple[dict, list[dict]]:
    """Scene `index`'s image entry and annotations, as its subset's annotations.json has them."""
    coco = _subset_coco(sdir)
    image = next(im for im in coco["images"] if scene_index(im["id"]) == index)
    return image, [a for a in coco["annotations"] if a["image_id"] == image["id"]]


def _named_difference(want: dict, want_name: str, image: dict, anns: list[dict], have_name: str) -> str:
    """': field F is X in <want_name>, Y <have_name>' for the first field where a scene's COCO
    entries differ from `want` (annotation_fields form)."""
    d = first_difference(want, annotation_fields(image, anns))
    return "" if d is None else f": {d[0]} is {d[1]!r} in {want_name}, {d[2]!r} {have_name}"


def _check_reproducible(root: Path, meta: dict, digests: dict, sample: int, seed: int, rep: VerifyReport,
                        log: Callable[[str], None]) -> None:
    if sample <= 0 or not digests:
        return
    rng = np.random.default_rng(seed)
    roots = {subset: root / subset for subset in digests}
    done, which = 0, []
    compare = ("rgb", "depth", "segmentation", "annotations")
    if meta.get("renderer") == "egl":  # OpenGL's colour output is not bit-stable between renders
        compare = ("depth", "segmentation", "annotations")
        rep.lines.append("reproducibility: EGL data; comparing depth, segmentation and annotations "
                         "(its RGB is not bit-stable, docs/SCALE.md)")
    for subset, have in digests.items():
        if not have:
            continue
        picks = sorted(rng.choice(sorted(have), size=min(sample, len(have)), replace=False).tolist())
        records, _ = run_shard(meta["split"], meta["seed"], subset, picks, None, meta["image_size"],
                               meta.get("renderer", "tiny"))
        for rec in records:
            i = rec["index"]
            fresh = {**{k: rec["scene"][f"{k}_sha256"] for k in FILES},
                     "annotations": annotation_digest(rec["image"], rec["annotations"])}
            for k, v in fresh.items():
                if k in compare and have[i][k] != v:
                    what = f"{subset} scene {i:06d} {k}"
                    if k == "annotations":
                        image, anns = _scene_coco(roots[subset], i)
                        what += _named_difference(annotation_fields(image, anns), "the data",
                                                  rec["image"], rec["annotations"], "regenerated here")
                    rep.problems.append(f"not reproducible here: {what}")
            done += 1
        log(f"regenerated {len(picks)} scenes of {subset}")
        which += [f"{subset} {i}" for i in picks]
    rep.lines.append(f"reproducibility: {done} sampled scenes regenerated, "
                     f"{'identical' if not any('reproducible' in p for p in rep.problems) else 'DIFFERENT'} "
                     f"(seed {seed}: {', '.join(which)})")
