"""Where a generated dataset's files are, and the one rule every command names data by.

    DIR/dataset.json                  a dataset folder (what `generate --out DIR` writes)
    DIR/.lock                         held while a generate run writes DIR
    DIR/<subset>/                     a subset folder: train, val or test, with
        annotations.json              COCO annotations
        scenes.parquet                the index: a row per scene (files, digests, camera)
        objects.parquet               a row per object (type, pose, shape parameters)
        images/NNNNNN.png             RGB; depth/ and segmentation/ alike
        .shards/                      records of made scenes until the subset is merged

The digests of a scene (its three PNGs from the index, its COCO entries) are defined here too:
the lock, verify and generate's repair compare them.

A command that reads a subset takes either a dataset folder with a subset name, or a subset
folder itself (`open_subset`); one that reads a whole dataset takes a dataset folder, or a
subset folder for that subset alone (`open_dataset`). Anything else gets one message saying
what the folder is and what to give instead.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from graspme_bench.errors import GraspmeError
from graspme_bench.io import dumps

DATASET_FILE = "dataset.json"
LOCK_FILE = ".lock"
ANNOTATIONS = "annotations.json"
SCENES_INDEX = "scenes.parquet"
OBJECTS_INDEX = "objects.parquet"
MERGED = (ANNOTATIONS, SCENES_INDEX, OBJECTS_INDEX)  # a subset's files made at the merge
SHARDS = ".shards"
SUBSETS = ("train", "val", "test")
FILES = ("rgb", "depth", "segmentation")  # a scene's PNGs, as the index names them
FOLDERS = {"rgb": "images", "depth": "depth", "segmentation": "segmentation"}


def scene_files(index: int) -> dict[str, str]:
    """The PNG paths of scene `index`, relative to its subset folder."""
    return {k: f"{FOLDERS[k]}/{index:06d}.png" for k in FILES}


def annotation_digest(image: dict, annotations: list[dict]) -> str:
    """SHA-256 of a scene's COCO entries (its image entry and its annotations, canonical JSON)."""
    return hashlib.sha256(dumps({"image": image, "annotations": annotations})).hexdigest()


def scene_digests(subset_dir: Path, coco: dict | None = None,
                  rows: list[dict] | None = None) -> dict[int, dict[str, str]]:
    """Per scene index: the SHA-256 of its three PNGs (from the index) and of its COCO entries.
    `coco` and `rows` (annotations.json, scenes.parquet) are read unless given."""
    import pyarrow.parquet as pq

    if coco is None:
        coco = json.loads((subset_dir / ANNOTATIONS).read_bytes())
    if rows is None:
        rows = pq.read_table(subset_dir / SCENES_INDEX).to_pylist()
    by_image: dict[int, list] = {}
    for a in coco["annotations"]:
        by_image.setdefault(a["image_id"], []).append(a)
    rows = {r["index"]: r for r in rows}
    return {im["id"]: {**{k: rows[im["id"]][f"{k}_sha256"] for k in FILES},
                       "annotations": annotation_digest(im, by_image.get(im["id"], []))}
            for im in coco["images"]}


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def annotations_sha256(subset_dir: Path) -> str:
    """SHA-256 of a subset's annotations.json: the ground truth's identity in reports, entries
    and leaderboard/official.json."""
    return file_sha256(Path(subset_dir) / ANNOTATIONS)


def damaged_files(subset_dir: Path, rows: list[dict]) -> list[tuple[int, Path, str]]:
    """(scene index, file, "missing" | "changed") for every scene file the index lists that is
    absent or whose SHA-256 is not the recorded one."""
    out = []
    for r in rows:
        for k in FILES:
            f = subset_dir / r[f"{k}_file"]
            if not f.is_file():
                out.append((r["index"], f, "missing"))
            elif file_sha256(f) != r[f"{k}_sha256"]:
                out.append((r["index"], f, "changed"))
    return out


def is_dataset(path: Path) -> bool:
    return (Path(path) / DATASET_FILE).is_file()


def is_subset(path: Path) -> bool:
    return (Path(path) / ANNOTATIONS).is_file()


def subsets_in(dataset: Path) -> list[str]:
    return [s for s in SUBSETS if is_subset(Path(dataset) / s)]


def _what(path: Path) -> str:
    if not path.exists():
        return f"{path} does not exist"
    if not path.is_dir():
        return f"{path} is a file, not a folder"
    if not any(path.iterdir()):
        return f"{path} is an empty folder"
    return f"{path} is not a folder made by graspme-bench generate"


def open_subset(path: str | Path, subset: str | None = None) -> Path:
    """The subset folder meant by `path` (a dataset folder, with `subset`; or a subset folder,
    with `subset` unset or naming it)."""
    path = Path(path)
    if is_subset(path):
        if subset is not None and subset != path.name:
            raise GraspmeError(f"{path} is the subset folder of {path.name!r}, not {subset!r}: "
                               f"give {path.parent} with the subset {subset}, or {path.parent / subset}")
        return path
    if is_dataset(path):
        have = subsets_in(path)
        if subset is None:
            raise GraspmeError(f"{path} is a dataset folder: name its subset "
                               f"({', '.join(have) or 'it has none yet'})")
        if subset not in have:
            raise GraspmeError(f"{path} has no {subset} subset (it has: {', '.join(have) or 'none'}); "
                               f"generate it first")
        return path / subset
    raise GraspmeError(f"{_what(path)}: give a dataset folder and a subset, or a subset folder, "
                       f"e.g. data/part and test, or data/part/test")


@dataclass(frozen=True)
class DatasetView:
    """A dataset folder and the subsets of it a command is to read."""

    root: Path
    subsets: tuple[str, ...]
    meta: dict


def open_dataset(path: str | Path) -> DatasetView:
    """A dataset folder (all its subsets) or a subset folder (that subset alone)."""
    path = Path(path)
    if is_dataset(path):
        root, chosen = path, None
    elif is_subset(path) and is_dataset(path.parent):
        root, chosen = path.parent, path.name
    else:
        raise GraspmeError(f"{_what(path)}: give a dataset folder (what generate wrote, with "
                           f"{DATASET_FILE}) or one of its subset folders")
    try:
        meta = json.loads((root / DATASET_FILE).read_bytes())
    except (OSError, ValueError):
        raise GraspmeError(f"{root / DATASET_FILE} is unreadable: verify {root}") from None
    subsets = (chosen,) if chosen else tuple(s for s in meta.get("subsets", {}) if is_subset(root / s))
    return DatasetView(root, subsets, meta)
