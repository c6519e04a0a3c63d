"""Baseline plugins, found through the entry-point group `graspme_bench.baselines`.

A plugin is an object with `name`, `description`, `options` (a tuple of options.Option, may be
empty) and ``predict(subset_dir: Path, options: dict) -> list[dict]`` (COCO results records). It
may also offer training: `train_options` and ``train(data: Path, options: dict, log) -> Path``
(the trained model), and a per-image hook for `clutter`: ``image_predictor(subset_dir, options)``
returning a function of one Observation (baselines/observation.py) to its records.
Plugins are loaded only when named; their errors are raised, not hidden.
A name may also be ``module:attribute``. docs/PLUGINS.md shows how to write one.

`run` and `train` are how every caller (the CLI, the leaderboard, the Python API) calls a plugin:
they check the given options against the declared ones and fill in the defaults.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Callable
from importlib.metadata import entry_points
from pathlib import Path
from typing import Protocol

from graspme_bench.baselines.options import Option, did_you_mean, resolve
from graspme_bench.errors import GraspmeError, OptionError

GROUP = "graspme_bench.baselines"
_log = logging.getLogger(__name__)


class Baseline(Protocol):
    name: str
    description: str
    options: tuple[Option, ...]

    def predict(self, subset_dir: Path, options: dict) -> list[dict]: ...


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
    raise GraspmeError(f"unknown baseline {name!r}{did_you_mean(name, eps)}; "
                       f"known: {', '.join(sorted(eps)) or 'none'}")


def _plugin(plugin: str | Baseline) -> Baseline:
    return get(plugin) if isinstance(plugin, str) else plugin


def run_options(plugin: Baseline) -> tuple[Option, ...]:
    return tuple(getattr(plugin, "options", ()))


def train_options(plugin: Baseline) -> tuple[Option, ...]:
    return tuple(getattr(plugin, "train_options", ()))


def trains(plugin: Baseline) -> bool:
    return callable(getattr(plugin, "train", None))


def has_image_hook(plugin: Baseline) -> bool:
    return callable(getattr(plugin, "image_predictor", None))


def require_image_hook(plugin: Baseline) -> None:
    if not has_image_hook(plugin):
        able = [n for n in known() if has_image_hook(get(n))]
        raise GraspmeError(f"baseline {plugin.name} has no per-image hook (image_predictor), which clutter "
                           f"needs (docs/PLUGINS.md); these have one: {', '.join(able) or 'none'}")


def image_predictor(plugin: str | Baseline, subset_dir: str | Path, options: dict | None = None):
    """The plugin's per-image predictor (baselines/observation.py), with `options` checked."""
    p = _plugin(plugin)
    require_image_hook(p)
    return p.image_predictor(Path(subset_dir), resolve(run_options(p), options, f"baseline {p.name}"))


def run(plugin: str | Baseline, subset_dir: str | Path, options: dict | None = None) -> list[dict]:
    """The predictions of `plugin` on a subset folder, with `options` checked and completed."""
    p = _plugin(plugin)
    return p.predict(Path(subset_dir), resolve(run_options(p), options, f"baseline {p.name}"))


def train(plugin: str | Baseline, data: str | Path, options: dict | None = None,
          log: Callable[[str], None] = _log.info) -> Path:
    """Train `plugin` on `data` (a dataset folder or its train subset); the trained model's path."""
    p = _plugin(plugin)
    if not trains(p):
        able = [n for n in known() if trains(get(n))]
        raise OptionError(f"baseline {p.name} does not train; these do: {', '.join(able) or 'none'}")
    return Path(p.train(Path(data), resolve(train_options(p), options, f"baseline train {p.name}"), log))
