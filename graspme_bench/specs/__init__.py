"""The benchmark's data files as frozen, validated specs: object definitions (objects.py), split
specs (split.py), the expressions their fields may hold (expr.py), and the registry of the
shipped splits, their seeding rule and their locks (registry.py)."""

from graspme_bench.specs.checker import content_digest
from graspme_bench.specs.objects import (
    COMMON_PART_FIELDS,
    MANIFOLDS,
    MAX_KEYPOINTS,
    PART_FIELDS,
    REQUIRED_PART_FIELDS,
    SETS,
    SYMMETRIES,
    Keypoint,
    MainAxisRule,
    MeshGeometry,
    ObjectDef,
    Param,
    Part,
    load_object_def,
)
from graspme_bench.specs.split import SceneSpec, SplitSpec, load_split_spec

__all__ = [
    "COMMON_PART_FIELDS", "MANIFOLDS", "MAX_KEYPOINTS", "PART_FIELDS", "REQUIRED_PART_FIELDS", "SETS",
    "SYMMETRIES", "Keypoint", "MainAxisRule", "MeshGeometry", "ObjectDef", "Param", "Part",
    "SceneSpec", "SplitSpec", "content_digest", "load_object_def", "load_split_spec",
]
