"""The object catalog: every definition in object_defs/ (one TOML file per type)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from graspme_bench.errors import DefinitionError
from graspme_bench.resources import data_dir
from graspme_bench.specs import ObjectDef, load_object_def


def load_catalog(folder: str | Path | None = None) -> dict[str, ObjectDef]:
    """All definitions in `folder` (default: the shipped object_defs/), by name, sorted."""
    folder = Path(folder) if folder is not None else data_dir("object_defs")
    defs: dict[str, ObjectDef] = {}
    for path in sorted(folder.glob("*.toml")):
        d = load_object_def(path)
        if d.name in defs:
            raise DefinitionError(str(path), "name", f"{d.name!r} is also defined in {defs[d.name].source}")
        if d.name != path.stem:
            raise DefinitionError(str(path), "name", f"{d.name!r} must match the file name {path.stem!r}")
        defs[d.name] = d
    return dict(sorted(defs.items()))


@lru_cache(maxsize=4)
def default_catalog() -> dict[str, ObjectDef]:
    return load_catalog()
