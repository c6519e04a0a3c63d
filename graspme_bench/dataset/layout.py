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


# Image ids are unique across the subsets of a split (benchmark 1.3): scene i of a subset is
# image SUBSET_ID_OFFSET[subset] + i, so predictions made on val and scored against test fail
# as images of another subset instead of scoring 0 in silence. Files keep the scene index.
IDS_PER_SUBSET = 1_000_000
SUBSET_ID_OFFSET = {"train": 0, "val": IDS_PER_SUBSET, "test": 2 * IDS_PER_SUBSET}


def image_id(subset: str, index: int) -> int:
    """The COCO image id of scene `index` of `subset`."""
    return SUBSET_ID_OFFSET[subset] + int(index)


def scene_index(image_id: int) -> int:
    """The scene index (file number) of an image id."""
    return int(image_id) % IDS_PER_SUBSET


def scene_files(index: int) -> dict[str, str]:
    """The PNG paths of scene `index`, relative to its subset folder."""
    return {k: f"{FOLDERS[k]}/{index:06d}.png" for k in FILES}


def annotation_digest(image: dict, annotations: list[dict]) -> str:
    """SHA-256 of a scene's COCO entries (its image entry and its annotations, canonical JSON)."""
    return hashlib.sha256(dumps({"image": image, "annotations": annotations})).hexdigest()


def annotation_fields(image: dict, annotations: list[dict]) -> dict:
    """A scene's COCO entries as a lock keeps them, to name what differs: every field as it is,
    except each mask's RLE counts, kept as their SHA-256 (the mask PNG's digest covers them)."""
    def short(a: dict) -> dict:
        seg = a.get("segmentation")
        if isinstance(seg, dict) and isinstance(seg.get("counts"), str):
            digest = hashlib.sha256(seg["counts"].encode()).hexdigest()
            a = {**a, "segmentation": {**seg, "counts": f"sha256:{digest}"}}
        return a
    return {"image": image, "annotations": [short(a) for a in annotations]}


def first_difference(a, b, path: str = "") -> tuple[str, object, object] | None:
    """The first place two JSON values differ, in key order of `a`: (path, value in a, value in b),
    e.g. ("annotations[2].keypoints[4]", 101.5, 101.4999); None when they are equal."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            if k not in a or k not in b:
                return (f"{path}.{k}".lstrip("."), a.get(k, "<absent>"), b.get(k, "<absent>"))
            if (d := first_difference(a[k], b[k], f"{path}.{k}")) is not None:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list):
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            if (d := first_difference(x, y, f"{path}[{i}]")) is not None:
                return d
        if len(a) != len(b):
            return (f"{path} length".lstrip("."), len(a), len(b))
        return None
    if a != b or type(a) is not type(b):
        return (path.lstrip("."), a, b)
    return None


def scene_digests(subset_dir: Path, coco: dict, rows: list[dict]) -> dict[int, dict[str, str]]:
    """Per scene index (not image id): the SHA-256 of its three PNGs (from the index `rows`) and
    of its COCO entries (in `coco`, the subset's annotations.json)."""
    by_image: dict[int, list] = {}
    for a in coco["annotations"]:
        by_image.setdefault(a["image_id"], []).append(a)
    rows = {r["index"]: r for r in rows}
    return {scene_index(im["id"]): {**{k: rows[scene_index(im["id"])][f"{k}_sha256"] for k in FILES},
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


def incomplete(path: Path) -> str | None:
    """What to say of a subset folder a stopped generate left (its scene records in .shards, not
    yet merged), or None when `path` is not one."""
    path = Path(path)
    shards = path / SHARDS
    if is_subset(path) or not shards.is_dir():
        return None
    made = 0
    for f in shards.glob("shard-*.json"):
        parts = f.stem.split("-")
        if len(parts) == 3 and parts[1].isdigit() and parts[2].isdigit():
            made += int(parts[2]) - int(parts[1]) + 1
    return (f"{path} is an incomplete subset: a generate was stopped after {made:,} of its scenes; "
            f"run the same `graspme-bench generate` command again to complete it (it resumes)")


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
            if incomplete(path / subset):
                raise GraspmeError(incomplete(path / subset))
            raise GraspmeError(f"{path} has no {subset} subset (it has: {', '.join(have) or 'none'}); "
                               f"generate it first")
        return path / subset
    if incomplete(path):
        raise GraspmeError(incomplete(path))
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
    elif incomplete(path):
        raise GraspmeError(incomplete(path))
    else:
        raise GraspmeError(f"{_what(path)}: give a dataset folder (what generate wrote, with "
                           f"{DATASET_FILE}) or one of its subset folders")
    try:
        meta = json.loads((root / DATASET_FILE).read_bytes())
    except (OSError, ValueError):
        raise GraspmeError(f"{root / DATASET_FILE} is unreadable: verify {root}") from None
    subsets = (chosen,) if chosen else tuple(s for s in meta.get("subsets", {}) if is_subset(root / s))
    return DatasetView(root, subsets, meta)


class DamagedDataset(GraspmeError):
    """A subset's merged file (annotations.json, an index) that cannot be read as one: says which
    and what, and how to make it again."""


def repair_hint(subset_dir: Path) -> str:
    return (f"; `graspme-bench verify {Path(subset_dir).parent}` says more, and `graspme-bench generate` "
            f"with the dataset's arguments and --repair makes it again")


_NUM = (int, float)


def _numbers(v, n: int) -> bool:
    return isinstance(v, list) and len(v) == n and all(type(x) in _NUM for x in v)


def _annotation_problem(n: int, a, images: set, cats: set, k: int) -> str | None:
    if not isinstance(a, dict) or type(a.get("id")) is not int:
        return f"annotation {n} is not an object with an integer id"
    if a.get("image_id") not in images or a.get("category_id") not in cats:
        return f"annotation {n} names no image or category of the file"
    if not _numbers(a.get("bbox"), 4):
        return f"annotation {n}: bbox is not 4 numbers"
    if not _numbers(a.get("keypoints"), 3 * k):
        return f"annotation {n}: keypoints are not {3 * k} numbers"
    seg = a.get("segmentation")
    if not (isinstance(seg, dict) and isinstance(seg.get("size"), list) and "counts" in seg
            and type(a.get("area")) in _NUM):
        return f"annotation {n}: segmentation is not an RLE, or area is missing"
    return None


def annotations_problem(coco) -> str | None:
    """What makes `coco` not a subset's annotations.json (None if nothing): the top level, and
    each image, annotation and category with the fields every reader takes from them."""
    if not isinstance(coco, dict):
        return (f"the top level is a {type(coco).__name__}, not an object with images, annotations "
                f"and categories")
    for key in ("images", "annotations", "categories"):
        if not isinstance(coco.get(key), list):
            return f"{key!r} is missing or not a list"
    cats = set()
    for n, c in enumerate(coco["categories"]):
        if not (isinstance(c, dict) and type(c.get("id")) is int and isinstance(c.get("name"), str)
                and isinstance(c.get("keypoints"), list)):
            return f"category {n} lacks an integer id, a name or its keypoint names"
        cats.add(c["id"])
    k = len(coco["categories"][0]["keypoints"]) if cats else 0
    images = set()
    for n, im in enumerate(coco["images"]):
        if not (isinstance(im, dict) and type(im.get("id")) is int and type(im.get("width")) is int
                and type(im.get("height")) is int and isinstance(im.get("file_name"), str)):
            return f"image {n} lacks an integer id, width or height, or a file_name"
        images.add(im["id"])
    for n, a in enumerate(coco["annotations"]):
        problem = _annotation_problem(n, a, images, cats, k)
        if problem:
            return problem
    return None


def read_annotations(subset_dir: Path, with_bytes: bool = False):
    """A subset's annotations.json, read and checked (DamagedDataset, one line, if it cannot be
    one); with its bytes when `with_bytes` (for its digest)."""
    path = Path(subset_dir) / ANNOTATIONS
    try:
        raw = path.read_bytes()
    except OSError:
        raise GraspmeError(f"no ground truth at {path} (a folder made by graspme-bench generate)") from None
    try:
        coco = json.loads(raw)
    except (ValueError, UnicodeDecodeError):
        raise DamagedDataset(f"{path} is damaged: not valid JSON (cut short?)"
                             f"{repair_hint(subset_dir)}") from None
    problem = annotations_problem(coco)
    if problem:
        raise DamagedDataset(f"{path} is damaged: {problem}{repair_hint(subset_dir)}")
    return (coco, raw) if with_bytes else coco


def read_image(subset_dir: Path, name: str):
    """A scene's PNG (`name` as annotations.json names it), loaded (DamagedDataset, one line, if
    it is missing or cannot be decoded)."""
    from PIL import Image, UnidentifiedImageError

    path = Path(subset_dir) / name
    try:
        img = Image.open(path)
        img.load()
    except FileNotFoundError:
        raise DamagedDataset(f"{path} is missing{repair_hint(subset_dir)}") from None
    except (OSError, UnidentifiedImageError, SyntaxError, ValueError) as e:
        raise DamagedDataset(f"{path} is damaged: not a readable image ({str(e)[:80]})"
                             f"{repair_hint(subset_dir)}") from None
    return img
