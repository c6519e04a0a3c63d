"""What a generate run is asked to make (`Request`), checked before any work starts, and the
planning figures its long-step message quotes."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from graspme_bench.errors import GraspmeError
from graspme_bench.specs.registry import get_split

SHARD_SIZE = 8
RENDERERS = ("tiny", "egl")  # tiny (TinyRenderer) is canonical; egl is never official


@dataclass(frozen=True)
class Request:
    split: str
    seed: int
    out: Path
    subsets: tuple[str, ...] = ()  # empty: every subset of the split
    scenes: int | None = None  # first N scenes of each subset; None: the official size
    subset_scenes: tuple[tuple[str, int], ...] = ()  # per subset: its first N scenes (over `scenes`)
    workers: int = 1
    image_size: int | None = None  # None: the split's size (512)
    renderer: str = "tiny"
    executor: str = "local"  # local (process pool) or ray
    address: str | None = None  # Ray cluster address; None: a local Ray instance
    ray_return_files: bool = False  # Ray workers send their files to the driver (no shared disk)
    shard_size: int | None = None  # scenes per shard; None: up to SHARD_SIZE, small runs smaller
    repair: bool = False  # check made scenes against the index and make damaged ones again


def validate(req: Request) -> None:
    spec = get_split(req.split)
    if req.seed < 0:
        raise GraspmeError(f"the seed must be >= 0, got {req.seed}")
    if req.scenes is not None and req.scenes < 1:
        raise GraspmeError(f"the number of scenes must be >= 1, got {req.scenes}")
    if req.workers < 1:
        raise GraspmeError(f"the number of workers must be >= 1, got {req.workers}")
    if req.image_size is not None and not 32 <= req.image_size <= 4096:
        raise GraspmeError(f"the image size must lie in [32, 4096], got {req.image_size}")
    if req.executor not in ("local", "ray"):
        raise GraspmeError(f"unknown executor {req.executor!r}; known: local, ray")
    if req.renderer not in RENDERERS:
        raise GraspmeError(f"unknown renderer {req.renderer!r}; known: {', '.join(RENDERERS)}")
    _validate_subsets(req, spec)


def _validate_subsets(req: Request, spec) -> None:
    known = [s for s, _ in spec.subsets]
    for s in [*req.subsets, *(s for s, _ in req.subset_scenes)]:
        if s not in known:
            raise GraspmeError(f"split {spec.name} has no subset {s!r}; it has {', '.join(known)}")
    for s, n in req.subset_scenes:
        if n < 1:
            raise GraspmeError(f"the number of scenes of {s} must be >= 1, got {n}")
    for s in req.subsets or known:
        n = scenes_of(req, s)
        if n is not None and n > spec.subset_size(s):
            raise GraspmeError(f"{n} scenes are more than the {spec.subset_size(s)} scenes "
                               f"of {spec.name}/{s}")


def scenes_of(req: Request, subset: str) -> int | None:
    """How many scenes of `subset` the request makes (None: the official size)."""
    return dict(req.subset_scenes).get(subset, req.scenes)


# Planning figures measured here (README.md, a fresh clone on 2 cores, 2026-12-23: 200 Part scenes
# in 21.1 s with 2 workers): files per 512 px scene, scenes a second a core.
BYTES_PER_SCENE_512 = 76_000
SCENES_PER_SECOND_PER_CORE = 4.7


def plan(scenes: int, workers: int, image_size: int = 512) -> str:
    """'about 3.0 GB and 1 h 11 min on 2 cores' for `scenes` scenes (the figures measured here)."""
    gb = scenes * BYTES_PER_SCENE_512 * (image_size / 512) ** 2 / 1e9
    seconds = scenes / (SCENES_PER_SECOND_PER_CORE * max(workers, 1))
    h, m = divmod(round(seconds / 60), 60)
    size = f"{gb:.1f} GB" if gb >= 0.1 else f"{gb * 1000:.0f} MB"
    return f"about {size} and {f'{h} h {m} min' if h else f'{max(m, 1)} min'} on {workers} core(s) here"
