"""Ultralytics datasets from a generated dataset folder: pose (`yolo-pose`) and segmentation
(`yolo-seg`).

OUT/images/<subset>/NNNNNN.png (hard links where possible), OUT/labels/<subset>/NNNNNN.txt and
OUT/data.yaml. What Ultralytics' label checker (`verify_image_label`) requires, and so what the
export does (docs/FORMAT.md, "Exports"):

- one line per object; coordinates normalised by the image size (9 decimals: 1e-6 px at 512 px);
  every value >= 0 and every coordinate <= 1, or the whole image is dropped ("ignoring corrupt
  image/label"); classes 0..nc-1 (our category_id - 1);
- pose: `class cx cy w h x1 y1 v1 ... xK yK vK` (5 + 3K columns; the box is the visible mask's).
  Ultralytics has no "exists but outside the image": such a keypoint, and padding (v = 0), is
  written `0 0 0` (not labelled), as its own COCO converter writes keypoints it has no position
  for. Keypoints in the image keep their flag (1 hidden, 2 visible);
- seg: `class x1 y1 x2 y2 ...`, the outline of the visible mask. A mask in several pieces (an
  object seen around another one) is joined into one polygon by zero-width bridges between
  the pieces, as Ultralytics' own `merge_multi_segment` joins COCO's multi-part polygons.
- data.yaml: path, the subsets that exist, names; pose adds `kpt_shape`, `flip_idx` (the
  identity: grasp keypoints have no left and right to swap in a flipped image), `kpt_names`
  (per class) and `kpt_oks_sigmas` (the split's sigma for each keypoint; without it Ultralytics
  scores OKS with 1/K).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
from pycocotools import mask as mask_utils

from graspme_bench.dataset.layout import open_dataset, read_annotations
from graspme_bench.io import write_bytes_atomic
from graspme_bench.keypoint_order import canonical, check_order, reversible_ids


def _link_or_copy(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.exists():
        dst.unlink()
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)


def _n(v: float) -> str:
    return f"{min(max(v, 0.0), 1.0):.9f}"


def pose_line(a: dict, w: int, h: int, reversible: frozenset = frozenset()) -> str:
    """One object's Ultralytics pose label line; a category in `reversible` gets the canonical
    keypoint order (graspme_bench/keypoint_order.py)."""
    x, y, bw, bh = a["bbox"]
    box = ((x + bw / 2) / w, (y + bh / 2) / h, bw / w, bh / h)
    parts = [str(a["category_id"] - 1)] + [_n(v) for v in box]
    kp = a["keypoints"]
    if a["category_id"] in reversible:
        kp = canonical(np.asarray(kp, dtype=np.float64).reshape(-1, 3)).reshape(-1).tolist()
    for i in range(0, len(kp), 3):
        u, v, f = kp[i], kp[i + 1], int(kp[i + 2])
        if f > 0 and 0 <= u < w and 0 <= v < h:
            parts += [_n(u / w), _n(v / h), str(f)]
        else:  # padding, or a keypoint outside the image: not labelled, for Ultralytics
            parts += ["0", "0", "0"]
    return " ".join(parts)


def mask_polygon(mask: np.ndarray) -> np.ndarray:
    """The outline [n, 2] of a binary mask as one polygon through the centres of its boundary
    pixels, in pixel indices, as Ultralytics' own COCO converter makes one from an RLE
    (cv2.findContours) and as its training rasterizer (cv2.fillPoly, boundary included) turns it
    back into the same pixels. Each piece (and hole) of the mask is traced along its edges; the
    pieces are joined by zero-width bridges between their nearest points, in order."""
    pieces = [_inset(p) for p in _outlines(mask)]
    if not pieces:
        return np.zeros((0, 2))
    out = pieces[0]
    for p in pieces[1:]:
        d = ((out[:, None, :] - p[None, :, :]) ** 2).sum(-1)
        i, j = np.unravel_index(int(np.argmin(d)), d.shape)
        rolled = np.roll(p, -j, axis=0)
        out = np.concatenate([out[: i + 1], rolled, rolled[:1], out[i:]])
    return out


def _inset(loop: np.ndarray) -> np.ndarray:
    """A rectilinear loop of pixel corners (the mask on its left) moved half a pixel inwards,
    onto the boundary pixels' centres, and expressed in pixel indices (centre of pixel i = i)."""
    prev, nxt = np.roll(loop, 1, axis=0), np.roll(loop, -1, axis=0)
    d_in, d_out = np.sign(loop - prev), np.sign(nxt - loop)
    left = lambda d: np.stack([d[:, 1], -d[:, 0]], axis=1)  # noqa: E731  (y down)
    return loop + 0.5 * (left(d_in) + left(d_out)) - 0.5


def _outlines(mask: np.ndarray) -> list[np.ndarray]:
    """Every closed boundary of the mask (outer ones and holes) as a loop of pixel corners,
    following the edges between mask and non-mask pixels; collinear corners dropped."""
    m = np.pad(mask.astype(bool), 1)
    inner = m[1:-1, 1:-1]
    edges: dict[tuple[int, int], list[tuple[int, int]]] = {}
    # directed edges with the mask on their left (x right, y down), found with numpy; only the
    # boundary (a few hundred edges an object) is walked in Python
    for free, start, end in (
            (~m[:-2, 1:-1], (1, 0), (0, 0)),  # top edge, right to left
            (~m[2:, 1:-1], (0, 1), (1, 1)),   # bottom edge, left to right
            (~m[1:-1, :-2], (0, 0), (0, 1)),  # left edge, downwards
            (~m[1:-1, 2:], (1, 1), (1, 0))):  # right edge, upwards
        ys, xs = np.nonzero(inner & free)
        for y, x in zip(ys.tolist(), xs.tolist(), strict=True):
            edges.setdefault((x + start[0], y + start[1]), []).append((x + end[0], y + end[1]))
    loops = []
    while edges:
        start = next(iter(edges))
        loop, cur = [start], start
        while True:
            nxt = edges[cur].pop()
            if not edges[cur]:
                del edges[cur]
            if nxt == start:
                break
            loop.append(nxt)
            cur = nxt
            if cur not in edges:
                break
        pts = np.array(loop, dtype=np.float64)
        prev, nxt = np.roll(pts, 1, axis=0), np.roll(pts, -1, axis=0)
        turn = (pts - prev)[:, 0] * (nxt - pts)[:, 1] - (pts - prev)[:, 1] * (nxt - pts)[:, 0]
        loops.append(pts[turn != 0])
    loops.sort(key=lambda p: -len(p))
    return loops


def seg_line(a: dict, w: int, h: int, reversible: frozenset = frozenset()) -> str:
    """One object's Ultralytics segmentation label line (no keypoints: `reversible` unused)."""
    poly = mask_polygon(mask_utils.decode(a["segmentation"]))
    return " ".join([str(a["category_id"] - 1)] +
                    [f"{_n(x / w)} {_n(y / h)}" for x, y in poly])


def read_pose_labels(path: Path, image_id: int, w: int, h: int) -> list[dict]:
    """A pose label file read back as predictions (score 1), as a model that learnt the labels
    exactly would predict: class + 1 is the category id, the box back to [x, y, w, h] pixels, a
    keypoint written `0 0 0` back at (0, 0)."""
    out = []
    for line in Path(path).read_text().splitlines():
        v = [float(x) for x in line.split()]
        cx, cy, bw, bh = v[1] * w, v[2] * h, v[3] * w, v[4] * h
        kp = np.array(v[5:], dtype=np.float64).reshape(-1, 3) * [w, h, 1]
        out.append({"image_id": image_id, "category_id": int(v[0]) + 1, "score": 1.0,
                    "bbox": [cx - bw / 2, cy - bh / 2, bw, bh], "keypoints": kp.reshape(-1).tolist()})
    return out


def pose_summary(subset_dir: Path, labels_dir: Path, coco: dict) -> dict:
    """What the pose labels of a subset cannot carry: the keypoints that exist (v > 0) but lie
    outside the image, which Ultralytics cannot label, and the AP_kp ceiling of a model that
    learns the labels exactly: the ground truth with the keypoints its label leaves out (read
    back from the label files, `0 0 0`) at (0, 0), the labelled ones where the truth has them.

    Not the label files' coordinates: they carry 9 decimals, and a 2-keypoint object with one
    keypoint left out has an OKS of exactly 0.5 with exact coordinates, COCO's first threshold.
    The labels' rounding (1e-8 px) put that OKS on either side of 0.5 depending on how a
    machine's exp() rounds a number within 1e-16 of 1, so the figure differed between machines."""
    from graspme_bench.score.coco import evaluate
    from graspme_bench.score.groundtruth import load_ground_truth
    from graspme_bench.score.validate import canonical_order

    existing = dropped = objects_dropped = 0
    sizes = {im["id"]: (im["width"], im["height"]) for im in coco["images"]}
    by_image: dict[int, list[dict]] = {}
    for a in coco["annotations"]:
        by_image.setdefault(a["image_id"], []).append(a)
        w, h = sizes[a["image_id"]]
        kp = np.asarray(a["keypoints"], dtype=np.float64).reshape(-1, 3)
        real = kp[:, 2] > 0
        out = real & ~((kp[:, 0] >= 0) & (kp[:, 0] < w) & (kp[:, 1] >= 0) & (kp[:, 1] < h))
        existing += int(real.sum())
        dropped += int(out.sum())
        objects_dropped += bool(out.any())
    records = []
    for im in coco["images"]:
        labels = read_pose_labels(labels_dir / f"{im['id']:07d}.txt", im["id"], im["width"], im["height"])
        for r, a in zip(labels, by_image.get(im["id"], []), strict=True):  # written in this order
            kp = np.asarray(a["keypoints"], dtype=np.float64).reshape(-1, 3)
            left_out = (np.asarray(r["keypoints"]).reshape(-1, 3) == 0).all(axis=1)
            kp[left_out] = 0.0
            records.append({**r, "keypoints": kp.reshape(-1).tolist()})
    # in the scorer's order (equal scores by content), as `score` would rank these records
    records = canonical_order(records)
    ceiling = evaluate(load_ground_truth(subset_dir), records, "keypoints", False)[0] if records else None
    return {"objects": len(coco["annotations"]), "keypoints": existing, "keypoints_not_labelled": dropped,
            "objects_with_keypoints_not_labelled": objects_dropped,
            "ap_kp_of_the_labels": None if ceiling is None else round(ceiling, 2)}


def _data_yaml(out: Path, meta: dict, subsets, cats: list[dict], task: str, keypoint_order: str) -> list[str]:
    yaml = [f"# graspme-bench {meta['split']} (seed {meta['seed']}, benchmark "
            f"{meta.get('benchmark_version')}), exported for Ultralytics {task}", f"path: {out.resolve()}"]
    for subset in ("train", "val", "test"):
        if subset in subsets:
            yaml.append(f"{subset}: images/{subset}")
    yaml += ["names:"] + [f"  {i}: {c['name']}" for i, c in enumerate(cats)]
    if task == "pose":
        k = len(cats[0]["keypoints"])
        sigma = float(meta.get("oks_sigma", 0.05))
        flip = list(range(k))
        if keypoint_order == "canonical":
            if len(reversible_ids(cats)) == len(cats) and k == 2:
                # every type reversible with 2 keypoints (Simple): swapping them on a horizontal
                # flip keeps kp1 the left end
                flip = [1, 0]
                yaml.append("# keypoint order: canonical; flip_idx swaps the ends so a flip keeps it")
            else:
                yaml.append("# keypoint order: canonical for the reversible types; one flip_idx cannot "
                            "reorder them per class: train with fliplr=0.0")
        yaml += [f"kpt_shape: [{k}, 3]", f"flip_idx: [{', '.join(str(i) for i in flip)}]",
                 f"kpt_oks_sigmas: [{', '.join(f'{sigma:g}' for _ in range(k))}]", "kpt_names:"]
        for i, c in enumerate(cats):
            yaml += [f"  {i}:"] + [f"    - {n}" for n in c["keypoints"]]
    return yaml


def _export(data: Path, out: Path, line, task: str, log=lambda m: None,
            keypoint_order: str = "as-labelled", summary: bool = True) -> Path:
    view = open_dataset(data)
    data, out, meta = view.root, Path(out), view.meta
    cats = None
    summaries: dict = {}
    for subset in view.subsets:
        coco = read_annotations(data / subset)
        cats = coco["categories"]
        by_image: dict[int, list[dict]] = {}
        for a in coco["annotations"]:  # once: the export is linear in the number of scenes
            by_image.setdefault(a["image_id"], []).append(a)
        rev: frozenset = frozenset()
        if keypoint_order == "canonical":
            rev = frozenset(reversible_ids(cats))
        for im in coco["images"]:
            stem = f"{im['id']:07d}"  # named by COCO image id: int(stem) is the image_id to score
            _link_or_copy(data / subset / im["file_name"], out / "images" / subset / f"{stem}.png")
            lines = [line(a, im["width"], im["height"], rev) for a in by_image.get(im["id"], [])]
            write_bytes_atomic(out / "labels" / subset / f"{stem}.txt",
                               "".join(f"{x}\n" for x in lines).encode(), durable=False)
        if task == "pose" and summary:
            s = summaries[subset] = pose_summary(data / subset, out / "labels" / subset, coco)
            log(f"{subset}: {s['keypoints_not_labelled']:,} of {s['keypoints']:,} keypoints lie outside "
                f"the image and cannot be labelled for Ultralytics "
                f"({s['objects_with_keypoints_not_labelled']:,} of {s['objects']:,} objects); the labels "
                f"read back score AP_kp {s['ap_kp_of_the_labels']} (the ceiling of a model that learns "
                f"them exactly)")
    yaml = _data_yaml(out, meta, view.subsets, cats, task, keypoint_order)
    if summaries:
        from graspme_bench.io import write_json_atomic

        write_json_atomic(out / "export.json", {"task": task, "subsets": summaries})
    path = out / "data.yaml"
    write_bytes_atomic(path, ("\n".join(yaml) + "\n").encode())
    return path


def export_yolo_pose(data: Path, out: Path, log=lambda m: None,
                     keypoint_order: str = "as-labelled", summary: bool = True) -> Path:
    """The pose export; also OUT/export.json, per subset what the labels cannot carry (summary:
    False leaves that out, for a caller that needs only the dataset Ultralytics reads).
    keypoint_order "canonical": reversible types listed left end first (keypoint_order.py)."""
    return _export(data, out, pose_line, "pose", log, check_order(keypoint_order), summary)


def export_yolo_seg(data: Path, out: Path) -> Path:
    return _export(data, out, seg_line, "segment")
