"""Ground truth of one generated subset, as the scorer needs it."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

from graspme_bench.dataset.layout import DATASET_FILE, read_annotations
from graspme_bench.errors import GraspmeError


@dataclass
class GroundTruth:
    coco: dict  # the annotations.json content
    subset_dir: Path
    digest: str  # SHA-256 of annotations.json
    num_keypoints: int
    oks_sigma: float
    split: str | None
    subset: str | None

    @cached_property  # built once: the matching asks for it for every pair
    def images(self) -> dict[int, dict]:
        return {im["id"]: im for im in self.coco["images"]}

    @cached_property
    def categories(self) -> dict[int, dict]:
        return {c["id"]: c for c in self.coco["categories"]}

    def permutations(self, category_id: int) -> list[list[int]]:
        """Keypoint orders describing the same manifold (identity first), from the category's
        symmetry and its k real keypoints (docs/METRICS.md)."""
        c = self.categories[category_id]
        k = c.get("num_object_keypoints", self.num_keypoints)
        return symmetry_permutations(c.get("symmetry", "none"), k)


def symmetry_permutations(symmetry: str, k: int) -> list[list[int]]:
    ident = list(range(k))
    if symmetry == "reversible":
        return [ident, ident[::-1]]
    if symmetry == "cyclic":
        rots = [[(i + s) % k for i in range(k)] for s in range(k)]
        return rots + [r[::-1] for r in rots]
    return [ident]


def load_ground_truth(subset_dir: Path) -> GroundTruth:
    coco, raw = read_annotations(subset_dir, with_bytes=True)
    meta = {}
    ds = Path(subset_dir).parent / DATASET_FILE
    if ds.exists():
        try:
            meta = json.loads(ds.read_bytes())
        except ValueError:
            meta = None
        if not isinstance(meta, dict):
            raise GraspmeError(f"{ds} is damaged: not a JSON object (graspme-bench generate writes it)")
    k = meta.get("num_keypoints") or len(coco["categories"][0]["keypoints"])
    return GroundTruth(coco=coco, subset_dir=Path(subset_dir), digest=hashlib.sha256(raw).hexdigest(),
                       num_keypoints=int(k), oks_sigma=float(meta.get("oks_sigma", 0.05)),
                       split=coco.get("info", {}).get("split"), subset=coco.get("info", {}).get("subset"))
