"""Where a generated dataset's files are, and the one rule every command names data by.

    DIR/dataset.json                 a dataset folder (what `generate --out DIR` writes)
    DIR/<subset>/annotations.json    a subset folder: train, val or test

A command that reads a subset takes either a dataset folder with a subset name, or a subset
folder itself (`open_subset`); one that reads a whole dataset takes a dataset folder, or a
subset folder for that subset alone (`open_dataset`). Anything else gets one message saying
what the folder is and what to give instead.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from graspme_bench.errors import GraspmeError

DATASET_FILE = "dataset.json"
ANNOTATIONS = "annotations.json"
SUBSETS = ("train", "val", "test")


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
                               f"give {path.parent} --subset {subset}, or {path.parent / subset}")
        return path
    if is_dataset(path):
        have = subsets_in(path)
        if subset is None:
            raise GraspmeError(f"{path} is a dataset folder: name the subset with --subset "
                               f"({', '.join(have) or 'it has none yet'})")
        if subset not in have:
            raise GraspmeError(f"{path} has no {subset} subset (it has: {', '.join(have) or 'none'}); "
                               f"make it with graspme-bench generate --subset {subset}")
        return path / subset
    raise GraspmeError(f"{_what(path)}: give a dataset folder (with --subset) or a subset folder, "
                       f"e.g. data/part --subset test or data/part/test")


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
        raise GraspmeError(f"{_what(path)}: give a dataset folder (what generate --out wrote, with "
                           f"{DATASET_FILE}) or one of its subset folders")
    try:
        meta = json.loads((root / DATASET_FILE).read_bytes())
    except (OSError, ValueError):
        raise GraspmeError(f"{root / DATASET_FILE} is unreadable: run graspme-bench verify {root}") from None
    subsets = (chosen,) if chosen else tuple(s for s in meta.get("subsets", {}) if is_subset(root / s))
    return DatasetView(root, subsets, meta)
