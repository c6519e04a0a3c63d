"""Split specs (splits/*.toml) as frozen dataclasses, read and validated (docs/FORMAT.md)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from graspme_bench.specs.checker import Checker, read_toml
from graspme_bench.specs.objects import MAX_KEYPOINTS


@dataclass(frozen=True)
class SceneSpec:
    """Randomization ranges of a scene (metres, degrees, unitless weights); see splits/*.toml."""

    objects_per_scene: tuple[int, int]
    table_size: tuple[float, float]
    table_thickness: float
    drop_area: float
    drop_height: tuple[float, float]
    drop_spacing: float
    camera_elevation: tuple[float, float]
    camera_azimuth: tuple[float, float]
    camera_distance: tuple[float, float]
    camera_fov: tuple[float, float]
    target_jitter: float
    near: float
    far: float
    light_distance: tuple[float, float]
    light_elevation: tuple[float, float]
    light_color: tuple[float, float]
    light_ambient: tuple[float, float]
    light_diffuse: tuple[float, float]
    light_specular: tuple[float, float]
    shadows: bool
    max_settle_steps: int
    settle_linear_velocity: float
    settle_angular_velocity: float
    max_redraws: int


@dataclass(frozen=True)
class SplitSpec:
    name: str
    benchmark_version: str
    objects: tuple[str, ...]
    num_keypoints: int
    oks_sigma: float
    image_size: int
    subsets: tuple[tuple[str, int], ...]
    scene: SceneSpec
    source: str
    digest: str

    def subset_size(self, subset: str) -> int:
        return dict(self.subsets)[subset]


def _scene(c: Checker, st: Any) -> SceneSpec:
    """The [scene] table; its fields and their kinds are SceneSpec's own."""
    if not isinstance(st, dict):
        raise c.fail("scene", "expected a table")
    kinds = {f.name: f.type for f in fields(SceneSpec)}
    c.only(st, kinds, "scene.")
    kw: dict[str, Any] = {}
    for name, kind in kinds.items():
        value, field = c.need(st, name, "scene."), f"scene.{name}"
        if kind == "tuple[float, float]":
            kw[name] = c.range_(value, field)
        elif kind == "float":
            kw[name] = c.number(value, field)
        elif kind == "int":
            kw[name] = c.integer(value, field, 1, 10**6)
        elif kind == "bool":
            if not isinstance(value, bool):
                raise c.fail(field, "expected true or false")
            kw[name] = value
        else:  # tuple[int, int]: a range of whole numbers
            lo, hi = c.range_(value, field)
            if lo < 1 or lo != int(lo) or hi != int(hi):
                raise c.fail(field, "expected whole numbers >= 1")
            kw[name] = (int(lo), int(hi))
    if not 0 < kw["near"] < kw["far"]:
        raise c.fail("scene.near", "need 0 < near < far")
    return SceneSpec(**kw)


def load_split_spec(path: str | Path) -> SplitSpec:
    """Read and validate one split spec file."""
    path = Path(path)
    data, digest = read_toml(path)
    c = Checker(str(path))
    c.only(data, {"name", "benchmark_version", "objects", "num_keypoints", "oks_sigma",
                  "image_size", "subsets", "scene"}, "")
    name = c.string(c.need(data, "name"), "name")
    version = c.string(c.need(data, "benchmark_version"), "benchmark_version")
    objs = c.need(data, "objects")
    if not isinstance(objs, list) or not objs or not all(isinstance(o, str) for o in objs):
        raise c.fail("objects", "expected a non-empty list of object type names")
    if len(set(objs)) != len(objs):
        raise c.fail("objects", "duplicate object type")
    k = c.integer(c.need(data, "num_keypoints"), "num_keypoints", 2, MAX_KEYPOINTS)
    sigma = c.number(c.need(data, "oks_sigma"), "oks_sigma")
    if not 0 < sigma < 1:
        raise c.fail("oks_sigma", "must lie in (0, 1)")
    size = c.integer(data.get("image_size", 512), "image_size", 32, 4096)
    subsets_t = c.need(data, "subsets")
    if not isinstance(subsets_t, dict) or not subsets_t:
        raise c.fail("subsets", "expected a table of subset = scene count")
    subsets = []
    for sname, n in subsets_t.items():
        if sname not in ("train", "val", "test"):
            raise c.fail(f"subsets.{sname}", "subsets are train, val and test")
        subsets.append((sname, c.integer(n, f"subsets.{sname}", 1, 10**7)))
    return SplitSpec(
        name=name, benchmark_version=version, objects=tuple(objs), num_keypoints=k,
        oks_sigma=sigma, image_size=size, subsets=tuple(subsets), scene=_scene(c, c.need(data, "scene")),
        source=str(path), digest=digest,
    )
