"""graspme-bench: a deterministic benchmark for grasp manifold estimation (GraspME).

The Python API (docs/API.md). Names are imported when first used, so `import graspme_bench`
stays light (no pybullet, no torch):

    import graspme_bench as gb
    root = gb.generate_split("part", subsets=("test",), scenes=4, out="data/part")
    preds = gb.baselines.run("oracle", gb.open_subset(root, "test"))
    report = gb.score_predictions(preds, data=root, subset="test")   # records, or a file path
    assert gb.verify_dataset(root).ok

(`generate`, `score` and `verify` are the names of the modules that do the work, so the
functions here are named for what they take.)
"""

from __future__ import annotations

import importlib
from pathlib import Path

__version__ = "0.1.0"

# public name -> (module, attribute)
_LAZY = {
    "GraspmeError": ("graspme_bench.errors", "GraspmeError"),
    "DefinitionError": ("graspme_bench.errors", "DefinitionError"),
    "OptionError": ("graspme_bench.errors", "OptionError"),
    "MissingDependency": ("graspme_bench.errors", "MissingDependency"),
    "PredictionsError": ("graspme_bench.score.validate", "PredictionsError"),
    "open_subset": ("graspme_bench.dataset.layout", "open_subset"),
    "open_dataset": ("graspme_bench.dataset.layout", "open_dataset"),
    "get_split": ("graspme_bench.specs.registry", "get_split"),
    "split_names": ("graspme_bench.specs.registry", "split_names"),
    "load_catalog": ("graspme_bench.objects.catalog", "load_catalog"),
    "baselines": ("graspme_bench.baselines", None),
    "Request": ("graspme_bench.generate.request", "Request"),
}

__all__ = ["__version__", "generate_split", "score_predictions", "verify_dataset", *sorted(_LAZY)]


def __getattr__(name: str):
    if name in _LAZY:
        module, attr = _LAZY[name]
        mod = importlib.import_module(module)
        return mod if attr is None else getattr(mod, attr)
    raise AttributeError(f"module 'graspme_bench' has no attribute {name!r}")


def generate_split(split: str, *, seed: int = 0, subsets: tuple[str, ...] = (), scenes: int | None = None,
             out: str | Path | None = None, workers: int | None = None, image_size: int | None = None,
             renderer: str = "tiny", progress: bool = False) -> Path:
    """Generate scenes of `split` (its official subsets and sizes unless narrowed) into `out`
    (default data/<split>); resumable and deterministic. Returns the dataset folder."""
    import os

    from graspme_bench.generate.request import Request
    from graspme_bench.generate.run import generate as run

    out = Path(out) if out is not None else Path("data") / split
    run(Request(split=split, seed=seed, subsets=tuple(subsets), scenes=scenes, out=out,
                workers=workers or os.cpu_count() or 1, image_size=image_size, renderer=renderer),
        progress=progress)
    return out


def score_predictions(predictions, *, data: str | Path | None = None, subset: str | None = None,
          split: str | None = None, seed: int | None = None, class_agnostic: bool = False,
          score_min: float = 0.5) -> dict:
    """The score report of `predictions`: a path to a predictions file, or the records (or the
    wrapper object) in memory. The ground truth: `data` (a dataset folder with `subset`, or a
    subset folder), or the official `split`/`subset`/`seed`. `score_min`: the operating point of
    the report's `operating_point` figures (docs/METRICS.md)."""
    from graspme_bench.score.api import score_file, score_records

    if isinstance(predictions, (str, Path)):
        return score_file(Path(predictions), data=data, subset=subset, split=split, seed=seed,
                          class_agnostic=class_agnostic, score_min=score_min)
    return score_records(predictions, data=data, subset=subset, split=split, seed=seed,
                         class_agnostic=class_agnostic, score_min=score_min)


def verify_dataset(root: str | Path, sample: int = 3, seed: int = 0):
    """Check a dataset folder (files, digests, the official lock, regeneration of `sample`
    scenes a subset): a report with `.ok`, `.problems` and `.lines`."""
    from graspme_bench.dataset.layout import open_dataset
    from graspme_bench.generate.verify import verify as run

    return run(open_dataset(root).root, sample, seed)
