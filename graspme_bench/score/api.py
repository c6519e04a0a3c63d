"""Scoring a predictions file end to end: ground truth, validation, metrics."""

from __future__ import annotations

import contextlib
import gc
import logging
import os
from collections.abc import Callable
from pathlib import Path

from graspme_bench.dataset.layout import ANNOTATIONS, DATASET_FILE, open_subset
from graspme_bench.errors import GraspmeError, OptionError
from graspme_bench.score.groundtruth import GroundTruth, load_ground_truth
from graspme_bench.score.report import SCORE_MIN, score
from graspme_bench.score.validate import (
    DEFAULT_MAX_MB,
    Predictions,
    PredictionsError,
    read_json,
    unwrap,
    validate_records,
)

_log = logging.getLogger(__name__)


def cache_dir() -> Path:
    return Path(os.environ.get("GRASPME_CACHE", Path.home() / ".cache" / "graspme-bench"))


def official_data_here(split: str, subset: str, seed: int, root: Path = Path("data")) -> Path | None:
    """data/<split>/<subset> when it is the complete official subset (what `generate --split
    SPLIT --seed SEED` wrote there: same seed, spec, benchmark version, size, renderer), else None."""
    import json

    from graspme_bench.specs.registry import get_split

    spec = get_split(split)
    sdir = Path(root) / split / subset
    try:
        meta = json.loads((sdir.parent / DATASET_FILE).read_bytes())
    except (OSError, ValueError):
        return None
    same = (meta.get("split") == split and meta.get("seed") == seed and meta.get("renderer") == "tiny"
            and meta.get("image_size") == spec.image_size
            and meta.get("benchmark_version") == spec.benchmark_version
            and meta.get("split_spec_sha256") == spec.digest
            and meta.get("subsets", {}).get(subset) == spec.subset_size(subset))
    return sdir if same and (sdir / ANNOTATIONS).is_file() else None


def resolve_ground_truth(data: Path | None, subset: str | None, split: str | None, seed: int | None,
                         log: Callable[[str], None] = _log.info, progress: bool = False,
                         check_first: Callable[[int, int], None] | None = None) -> GroundTruth:
    """`data` as a subset folder or a dataset folder (+ subset); or the official split/subset/
    seed, generated into the cache the first time (the full subset: it is what is scored).
    `check_first(scenes, image_size)` runs before any generation starts: the cheap checks of
    the predictions against what the ground truth will hold."""
    if data is not None:
        return load_ground_truth(open_subset(data, subset))
    if split is None or subset is None:
        raise GraspmeError("name the ground truth: a data folder (and its subset), or the official "
                           "split, subset and seed (or a predictions object that names them)")
    from graspme_bench.generate.request import Request
    from graspme_bench.generate.run import generate
    from graspme_bench.specs.registry import get_split

    spec = get_split(split)
    mine = official_data_here(split, subset, seed or 0)
    if mine is not None:
        log(f"ground truth {split}/{subset} (seed {seed or 0}): the official data already generated "
            f"in {mine}")
        return load_ground_truth(mine)
    out = cache_dir() / "datasets" / f"{split}-seed{seed or 0}"
    sdir = out / subset
    if not (sdir / ANNOTATIONS).exists():
        from graspme_bench.generate.request import plan

        if check_first is not None:
            check_first(spec.subset_size(subset), spec.image_size)

        n, cores = spec.subset_size(subset), os.cpu_count() or 1
        log(f"ground truth {split}/{subset} (seed {seed or 0}) is not cached: generating its {n:,} scenes "
            f"({plan(n, cores)}) into {out}; set GRASPME_CACHE to put the cache elsewhere, or score "
            f"with --data DIR/{subset} on data you generated")
        with _cyclic_gc(True):  # a long job of its own, however the scoring around it runs
            generate(Request(split=split, seed=seed or 0, subsets=(subset,), out=out,
                             workers=os.cpu_count() or 1, scenes=spec.subset_size(subset)), log=log,
                     progress=progress)
    return load_ground_truth(sdir)


def load_predictions(path: Path, gt: GroundTruth, max_mb: float = DEFAULT_MAX_MB,
                     parsed: tuple | None = None) -> Predictions:
    value, digest = parsed or read_json(Path(path), max_mb)
    raw, meta = unwrap(value)
    records, warnings = validate_records(raw, gt.images, set(gt.categories), gt.num_keypoints)
    return Predictions(records, digest, meta.get("split"), meta.get("subset"), meta.get("seed"), warnings)


@contextlib.contextmanager
def _cyclic_gc(on: bool):
    """Python's cycle collector on or off inside, as it was after. Scoring runs with it off: it
    builds millions of small acyclic objects (a file's records, COCO's copies of them), and the
    collector walks the young ones every 700 allocations and now and then all of them, about
    half the time of parsing a 55 MB file (docs/BENCHMARKS.md); reference counting frees them
    all the same."""
    was = gc.isenabled()
    (gc.enable if on else gc.disable)()
    try:
        yield
    finally:
        (gc.enable if was else gc.disable)()


def score_file(path: Path, *, data: Path | None = None, subset: str | None = None,
               split: str | None = None, seed: int | None = None, class_agnostic: bool = False,
               max_mb: float = DEFAULT_MAX_MB, log: Callable[[str], None] = _log.info,
               progress: bool = False, score_min: float = SCORE_MIN) -> dict:
    """The report for a predictions file (raises GraspmeError with a one-line message); `progress`
    shows a progress line if the official ground truth must be generated first."""
    path = Path(path)
    if not path.is_file():
        raise PredictionsError(f"no predictions file {path}")
    with _cyclic_gc(False):
        value, digest = read_json(path, max_mb)
        return _score_parsed(value, digest, data, subset, split, seed, class_agnostic, log, progress,
                             score_min)


def score_records(predictions: list | dict, *, data: Path | None = None, subset: str | None = None,
                  split: str | None = None, seed: int | None = None, class_agnostic: bool = False,
                  log: Callable[[str], None] = lambda m: None, score_min: float = SCORE_MIN) -> dict:
    """The report for predictions held in memory (a COCO results list, or the wrapper object),
    checked as a file would be; `predictions.sha256` is that of their canonical JSON."""
    import hashlib
    import json

    try:
        text = json.dumps(predictions, allow_nan=False, separators=(",", ":"))
    except (TypeError, ValueError) as e:
        raise PredictionsError(f"predictions are not plain JSON data: {e}") from None
    with _cyclic_gc(False):
        return _score_parsed(json.loads(text), hashlib.sha256(text.encode()).hexdigest(), data, subset,
                             split, seed, class_agnostic, log, score_min=score_min)


def _ids_first(raw: list, subset: str | None, split: str | None, scenes: int) -> None:
    """Before the official ground truth is generated (minutes to an hour): the records' image
    ids must be the subset's, which are known without it (docs/FORMAT.md, image ids)."""
    from graspme_bench.dataset.layout import SUBSET_ID_OFFSET, image_id

    if subset not in SUBSET_ID_OFFSET:
        return
    lo, hi = image_id(subset, 0), image_id(subset, scenes - 1)
    for i, r in enumerate(raw):
        v = r.get("image_id") if isinstance(r, dict) else None
        if type(v) is int and not lo <= v <= hi:
            raise PredictionsError(f"prediction {i}: image_id {v} is not an image of {split}/{subset} "
                                   f"({lo}..{hi}); nothing was generated")


def _score_parsed(value, digest: str, data, subset, split, seed, class_agnostic: bool,
                  log: Callable[[str], None], progress: bool = False, score_min: float = SCORE_MIN) -> dict:
    """Score parsed predictions (a list or the wrapper object) whose bytes had `digest`."""
    from graspme_bench.dataset.layout import is_subset

    raw, meta = unwrap(value)  # the wrapper may name the ground truth
    if meta.get("split"):
        from graspme_bench.specs.registry import split_names

        if meta["split"] not in split_names():
            raise PredictionsError(f"top level: unknown split {meta['split']!r}")
    # a subset folder names its subset; the wrapper's is then checked against it (below)
    named = subset if data is not None and is_subset(Path(data)) else subset or meta.get("subset")
    official = split or meta.get("split")
    gt = resolve_ground_truth(data, named, official, seed if seed is not None else meta.get("seed"), log,
                              progress, lambda scenes, _size: _ids_first(raw, named, official, scenes))
    have_seed = gt.coco.get("info", {}).get("seed")
    if data is not None:  # a data folder and an official split named as well: they must agree
        for key, given, have in (("split", split, gt.split), ("seed", seed, have_seed)):
            if given is not None and have is not None and given != have:
                raise OptionError(f"--{key} {given} conflicts with --data {data}, which holds {key} "
                                  f"{have}: give the data folder or the official --split, not both")
    for key, have in (("split", gt.split), ("subset", gt.subset), ("seed", have_seed)):
        if meta.get(key) is not None and have is not None and meta[key] != have:
            raise PredictionsError(f"top level: the predictions are for {key} {meta[key]!r}, the "
                                   f"ground truth is {have!r}")
    records, warnings = validate_records(raw, gt.images, set(gt.categories), gt.num_keypoints)
    for w in warnings:
        log(f"warning: {w}")
    preds = Predictions(records, digest, meta.get("split"), meta.get("subset"), meta.get("seed"), warnings)
    return score(gt, preds, class_agnostic, score_min)
