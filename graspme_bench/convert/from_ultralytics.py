"""Ultralytics' `save_json` predictions (`yolo pose val ... save_json=True`, and `yolo segment val`)
into graspme-bench predictions, for `graspme-bench convert ultralytics`.

What Ultralytics writes, per detection: `image_id` (int(stem) of the image file: our exports
name every image by its COCO image id), `category_id` (the class index + 1 in 8.4 for a dataset
that is not COCO, checked on 8.4.190's output; the class index itself in some older versions),
`bbox` [x, y, w, h] pixels, `score`, `keypoints` [x, y, conf] x K (pose) and `segmentation`
(an RLE, segment). What changes here:
- the category: class index -> the data.yaml's name -> the subset's category of that name (a
  name the subset does not have is refused). Ids count from 1 unless told otherwise or an id 0
  shows they count from 0; ids that fit neither are refused;
- the keypoints' third value: Ultralytics' confidence becomes v = 2 for the type's own
  keypoints and 0 for its padding (IoU_full reads v; OKS ignores it);
- a pose file and a segment file of the same images are merged: each segment detection's mask
  goes to the pose detection of the same image and category with the highest box IoU (>= 0.5,
  in order of score, one to one); masks nothing claims stay as box-and-mask detections.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from graspme_bench.errors import GraspmeError
from graspme_bench.score.manifold import box_iou

MERGE_IOU = 0.5


def read_names(data_yaml: Path) -> list[str]:
    """The class names of an Ultralytics data.yaml, by index: `names:` followed by `  i: name`
    lines (as `export yolo-pose` writes), or `names: [a, b, ...]`."""
    try:
        text = Path(data_yaml).read_text()
    except OSError as e:
        raise GraspmeError(f"cannot read {data_yaml}: {e.strerror}") from None
    flow = re.search(r"^names:\s*\[(.*)\]\s*$", text, re.M)
    if flow:
        return [n.strip().strip("'\"") for n in flow.group(1).split(",") if n.strip()]
    m = re.search(r"^names:\s*\n((?:[ \t]+\S.*\n?)+)", text, re.M)
    if not m:
        raise GraspmeError(f"{data_yaml} has no names: list")
    names: dict[int, str] = {}
    for line in m.group(1).splitlines():
        item = re.match(r"\s+(\d+)\s*:\s*(.+?)\s*$", line)
        if item:
            names[int(item.group(1))] = item.group(2).strip("'\"")
    if sorted(names) != list(range(len(names))):
        raise GraspmeError(f"{data_yaml}: names must be numbered 0..n-1")
    return [names[i] for i in range(len(names))]


def _load(path: Path) -> list[dict]:
    try:
        value = json.loads(Path(path).read_bytes())
    except (OSError, ValueError) as e:
        raise GraspmeError(f"cannot read {path}: {e}") from None
    if not isinstance(value, list) or not all(isinstance(r, dict) for r in value):
        raise GraspmeError(f"{path} is not an Ultralytics predictions.json (a list of detections)")
    return value


def _index_base(records: list[dict], n: int, base: str, path: Path) -> int:
    ids = {r.get("category_id") for r in records}
    if not all(isinstance(i, int) for i in ids):
        raise GraspmeError(f"{path}: category_id must be an integer in every detection")
    if base != "auto":
        b = int(base)
        bad = sorted(i for i in ids if not b <= i < n + b)
        if bad:
            raise GraspmeError(f"{path}: category_id {bad[0]} is not a class index from {b} for "
                               f"{n} classes")
        return b
    if 0 in ids and n in ids:
        raise GraspmeError(f"{path}: category ids run from 0 to {n}: more than the {n} classes of "
                           f"data.yaml (another model's file?)")
    if ids and (min(ids) < 0 or max(ids) > n):
        raise GraspmeError(f"{path}: category ids outside 0..{n} for {n} classes")
    return 0 if 0 in ids else 1  # Ultralytics 8.4 counts from 1; an id 0 can only count from 0


def _detections(path: Path | list[dict] | None, field: str, names: list[str], by_name: dict[str, dict],
                num_kp: int, image_ids: set[int], index_base: str) -> list[dict]:
    """One file's detections as ours (`field`: "keypoints" for pose, "segmentation" for segment)."""
    if path is None:
        return []
    raw = path if isinstance(path, list) else _load(path)  # a file, or records made in memory
    if isinstance(path, list):
        path = f"the model's {field} detections"  # how the messages below name them
    base = _index_base(raw, len(names), index_base, path) if raw else 0
    out = []
    for i, r in enumerate(raw):
        stem = r.get("image_id")
        image_id = int(stem) if isinstance(stem, str) and stem.isdigit() else stem
        if image_id not in image_ids:
            raise GraspmeError(f"{path}: detection {i}: image_id {stem!r} is not an image of this "
                               f"subset (export and predict on the same subset; files are named by id)")
        if field not in r:
            raise GraspmeError(f"{path}: detection {i} has no {field!r}")
        cat = by_name[names[r["category_id"] - base]]
        rec = {"image_id": image_id, "category_id": cat["id"], "score": float(r["score"]),
               "bbox": [float(v) for v in r["bbox"]]}
        if field == "keypoints":
            kp = np.asarray(r["keypoints"], dtype=np.float64).reshape(-1, 3)
            if len(kp) != num_kp:
                raise GraspmeError(f"{path}: detection {i} has {len(kp)} keypoints; the subset's "
                                   f"categories have {num_kp}")
            kp[:, 2] = 0
            kp[:int(cat.get("num_object_keypoints", num_kp)), 2] = 2  # the type's own; padding v = 0
            rec["keypoints"] = [float(v) for v in kp.reshape(-1)]
        else:
            rec["segmentation"] = r["segmentation"]
        out.append(rec)
    return out


def _merge(poses: list[dict], segs: list[dict]) -> int:
    """Give each pose detection, in order of score, the mask of the same image and category whose
    box overlaps its own most (IoU >= MERGE_IOU), one to one. Returns how many were merged."""
    taken = [False] * len(segs)
    by_key: dict[tuple[int, int], list[int]] = {}
    for j, s in enumerate(segs):
        by_key.setdefault((s["image_id"], s["category_id"]), []).append(j)
    merged = 0
    for p in sorted(poses, key=lambda r: -r["score"]):
        best, best_iou = None, MERGE_IOU
        js = by_key.get((p["image_id"], p["category_id"]), [])
        ious = box_iou(np.array([p["bbox"]], dtype=np.float64),
                       np.array([segs[j]["bbox"] for j in js], dtype=np.float64).reshape(-1, 4))[0]
        for j, iou in zip(js, ious.tolist(), strict=True):
            if not taken[j] and iou >= best_iou:
                best, best_iou = j, iou
        if best is not None:
            taken[best] = True
            p["segmentation"] = segs[best]["segmentation"]
            merged += 1
    segs[:] = [s for j, s in enumerate(segs) if not taken[j]]
    return merged


def convert(pose_json: Path | list[dict] | None, names: list[str], categories: list[dict],
            image_ids: set[int], seg_json: Path | list[dict] | None = None,
            index_base: str = "auto") -> tuple[list[dict], dict]:
    """The predictions, and counts of what was done. pose_json / seg_json: a file Ultralytics
    wrote, or the same records in memory (the `ultralytics` baseline plugin's)."""
    by_name = {c["name"]: c for c in categories}
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise GraspmeError(f"data.yaml's class {unknown[0]!r} is not a category of this subset "
                           f"(its categories: {', '.join(by_name)})")
    num_kp = len(categories[0]["keypoints"])
    poses = _detections(pose_json, "keypoints", names, by_name, num_kp, image_ids, index_base)
    segs = _detections(seg_json, "segmentation", names, by_name, num_kp, image_ids, index_base)
    n_segs = len(segs)
    merged = _merge(poses, segs)
    return poses + segs, {"pose": len(poses), "segment": n_segs, "merged": merged,
                          "unmerged_masks": len(segs)}
