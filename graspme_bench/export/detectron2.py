"""Registering a generated subset with detectron2 (detectron2 is imported only when called).

    from graspme_bench.export.detectron2 import register_graspme
    register_graspme("graspme_part_train", "data/part", "train")

registers a loader of detectron2's standard dataset dicts (boxes, RLE masks, keypoints) and the
metadata its keypoint head needs: `thing_classes`, `keypoint_names`, `keypoint_flip_map` (empty:
grasp keypoints have no left and right) and `keypoint_connection_rules` (the polyline).

Why not `register_coco_instances`: detectron2's COCO loader adds 0.5 to every keypoint, since it
reads COCO keypoints as integer pixel indices, while ours are already continuous coordinates
(docs/FORMAT.md); registered that way every label would move by half a pixel. The dicts built
here hold our coordinates exactly, in the continuous convention detectron2 uses inside.

detectron2 takes one list of keypoint names for a dataset. When every category names its
keypoints alike (the simple split: end_a, end_b) those are the names; otherwise the slots'
names kp1..kpK, with each category's own names under `graspme_keypoint_names`.

Scoring: use `graspme-bench score`. detectron2's `instances_to_coco_json` subtracts 0.5 from
predicted keypoints (to COCO's pixel indices); add it back before scoring (docs/TRAINING.md).
"""

from __future__ import annotations

import json
from pathlib import Path

from graspme_bench.dataset.layout import ANNOTATIONS, read_annotations
from graspme_bench.errors import GraspmeError, MissingDependency

BOX_MODE_XYWH_ABS = 1  # detectron2.structures.BoxMode.XYWH_ABS


def keypoint_metadata(coco: dict) -> dict:
    cats = coco["categories"]
    k = len(cats[0]["keypoints"])
    same = all(c["keypoints"] == cats[0]["keypoints"] for c in cats)
    names = list(cats[0]["keypoints"]) if same else [f"kp{i}" for i in range(1, k + 1)]
    # the polyline of the type with the most real keypoints: a connection rule is per name
    widest = max(cats, key=lambda c: len(c.get("skeleton", [])))
    rules = [(names[a - 1], names[b - 1], (0, 0, 0)) for a, b in widest.get("skeleton", [])]
    return {"thing_classes": [c["name"] for c in cats], "keypoint_names": names,
            "keypoint_flip_map": [], "keypoint_connection_rules": rules,
            "thing_dataset_id_to_contiguous_id": {c["id"]: i for i, c in enumerate(cats)},
            "graspme_keypoint_names": {c["name"]: list(c["keypoints"]) for c in cats}}


def dataset_dicts(subset_dir: str | Path) -> list[dict]:
    """detectron2's standard dataset dicts of a subset: one per image, our coordinates as they
    are (no half-pixel shift), category ids contiguous from 0, masks as COCO RLE."""
    sdir = Path(subset_dir)
    coco = read_annotations(sdir)
    contiguous = {c["id"]: i for i, c in enumerate(coco["categories"])}
    by_image: dict[int, list[dict]] = {}
    for a in coco["annotations"]:
        by_image.setdefault(a["image_id"], []).append(a)
    out = []
    for im in coco["images"]:
        out.append({"file_name": str(sdir / im["file_name"]), "height": im["height"], "width": im["width"],
                    "image_id": im["id"],
                    "annotations": [{"bbox": list(a["bbox"]), "bbox_mode": BOX_MODE_XYWH_ABS,
                                     "category_id": contiguous[a["category_id"]], "iscrowd": 0,
                                     "segmentation": dict(a["segmentation"]),
                                     "keypoints": [float(v) for v in a["keypoints"]]}
                                    for a in by_image.get(im["id"], [])]})
    return out


def register_graspme(name: str, data: str | Path, subset: str) -> None:
    try:
        from detectron2.data import DatasetCatalog, MetadataCatalog
    except ImportError:
        raise MissingDependency("detectron2", install="see docs/TRAINING.md") from None
    sdir = Path(data) / subset
    ann = sdir / ANNOTATIONS
    if not ann.exists():
        raise GraspmeError(f"no {ann}")
    coco = json.loads(ann.read_bytes())
    DatasetCatalog.register(name, lambda: dataset_dicts(sdir))
    MetadataCatalog.get(name).set(image_root=str(sdir), **keypoint_metadata(coco))
