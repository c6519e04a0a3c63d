"""Registering a generated subset with detectron2 (imported only when called).

    from graspme_bench.export.detectron2 import register_graspme
    register_graspme("graspme_part_train", "data/part", "train")

registers the COCO instances (boxes, masks, keypoints) and the keypoint metadata detectron2's
keypoint head needs: `keypoint_names`, `keypoint_flip_map` (empty: grasp keypoints have no
left/right) and `keypoint_connection_rules` (the manifold's polyline).
"""

from __future__ import annotations

import json
from pathlib import Path

from graspme_bench.errors import GraspmeError


def keypoint_metadata(coco: dict) -> dict:
    cat = coco["categories"][0]
    names = cat["keypoints"]
    rules = [(names[a - 1], names[b - 1], (0, 0, 0)) for a, b in cat.get("skeleton", [])]
    return {"keypoint_names": names, "keypoint_flip_map": [], "keypoint_connection_rules": rules}


def register_graspme(name: str, data: str | Path, subset: str) -> None:
    try:
        from detectron2.data import MetadataCatalog
        from detectron2.data.datasets import register_coco_instances
    except ImportError:
        raise GraspmeError("detectron2 is not installed (see docs/TRAINING.md)") from None
    sdir = Path(data) / subset
    ann = sdir / "annotations.json"
    if not ann.exists():
        raise GraspmeError(f"no {ann}")
    coco = json.loads(ann.read_bytes())
    register_coco_instances(name, {}, str(ann), str(sdir))
    MetadataCatalog.get(name).set(**keypoint_metadata(coco))
