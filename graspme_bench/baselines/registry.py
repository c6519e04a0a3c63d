"""Baseline plugins, found through the entry-point group `graspme_bench.baselines`.

A plugin is an object with `name`, `description` and
``predict(subset_dir: Path, options: dict) -> list[dict]`` (COCO results records). Plugins are
loaded only when named; their errors are raised, not hidden. A name may also be
``module:attribute``. docs/PLUGINS.md shows how to write one.
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from typing import Protocol

from graspme_bench.errors import GraspmeError

GROUP = "graspme_bench.baselines"


class Baseline(Protocol):
    name: str
    description: str

    def predict(self, subset_dir, options: dict) -> list[dict]: ...


def _entry_points() -> dict:
    found: dict = {}
    for ep in entry_points(group=GROUP):
        if ep.name in found and found[ep.name].value != ep.value:
            raise GraspmeError(f"two baselines are named {ep.name!r}: {found[ep.name].value} and {ep.value}")
        found[ep.name] = ep
    return found


def known() -> list[str]:
    return sorted(_entry_points())


def get(name: str) -> Baseline:
    """The baseline plugin `name` (an entry point, or module:attribute)."""
    eps = _entry_points()
    if name in eps:
        return eps[name].load()
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as e:
            raise GraspmeError(f"cannot load baseline {name!r}: {e}") from None
    raise GraspmeError(f"unknown baseline {name!r}; known: {', '.join(sorted(eps)) or 'none'}")
