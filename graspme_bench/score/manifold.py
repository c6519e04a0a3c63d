"""Grasp-manifold metrics over matched pairs (docs/METRICS.md).

Matching: per image (and per category unless class-agnostic), predictions in order of score
take the unmatched ground truth they overlap most, one to one, if that overlap is >= 0.5:
mask IoU when the prediction has a mask, else box IoU when it has a box, else OKS.
Each matched pair with predicted keypoints gives
- IoU_clip / IoU_full: the IoU of both manifolds' regions (the points within w / 2 of the
  polyline through the keypoints in order, w = max(3, round(0.1 * sqrt(w_box * h_box))) px from
  the ground-truth box, plus the polygon's interior for surfaces; as pixel coverage, see
  rasterize); "clip" uses the first k predicted keypoints (k = the ground truth's
  existing ones), "full" all K, except those the prediction itself flags absent (v = 0);
- mDist: mean distance of predicted keypoint i to ground-truth keypoint i over the k existing
  ones; mDist_sym the smallest over the type's allowed keypoint orders.

Beside them, without the matching, mDist_paper: the paper's "closest ground-truth keypoint set
per object": every prediction with keypoints is compared with the ground-truth object of its
image (any category) whose k keypoints are nearest on average, and that mean distance counts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pycocotools import mask as mask_utils

from graspme_bench.score.groundtruth import GroundTruth

MATCH_THRESHOLD = 0.5


@dataclass
class Pair:
    gt: dict
    pred: dict
    category_id: int  # the ground truth's


def line_width(gt_bbox: list[float]) -> int:
    return max(3, round(0.1 * math.sqrt(max(gt_bbox[2], 0.0) * max(gt_bbox[3], 0.0))))


def _segments(pts: np.ndarray, closed: bool) -> list[tuple[np.ndarray, np.ndarray]]:
    """The polyline's segments (the closing one too for a surface), each with its end points in
    a fixed order (the smaller (x, y) first), so that the arithmetic on a segment is the same
    whichever way the polyline runs or wherever a surface's vertex list starts."""
    ends = [(pts[i], pts[i + 1]) for i in range(len(pts) - 1)]
    if closed:
        ends.append((pts[-1], pts[0]))
    return [(a, b) if (a[0], a[1]) <= (b[0], b[1]) else (b, a) for a, b in ends]


def rasterize(points: np.ndarray, manifold: str, width: float, origin: tuple[int, int],
              size: tuple[int, int]) -> np.ndarray:
    """The manifold through `points` [n, 2] (pixels) as each pixel's coverage in [0, 1], an
    array of `size` (w, h) whose top-left pixel is at `origin`.

    The region is geometric: the points within width / 2 of the polyline (the distance to a
    segment, so round ends and joints), plus, for surfaces, the polygon's interior (even-odd
    rule). A pixel whose centre lies at distance d from the polyline is covered
    clip(0.5 + width / 2 - d, 0, 1): its area inside the region where the edge crosses it
    straight, so the IoU of two coverages is the IoU of the regions' areas (within 1 point of
    a 16 x 16 supersampling; the bare set of pixel centres within width / 2 was up to 6.6 points
    off at width 3). Exact arithmetic on each segment with its ends in a fixed order, no drawing
    library: the same coverage whichever way the polyline runs or where a surface's vertices
    start."""
    w, h = size
    pts = np.asarray(points, dtype=np.float64) - np.asarray(origin, dtype=np.float64)
    cover = np.zeros((h, w), dtype=np.float64)
    r = width / 2
    reach = r + 0.5  # beyond it a pixel is not covered at all
    closed = manifold == "surface" and len(pts) > 2
    segs = _segments(pts, closed) if len(pts) > 1 else [(pts[0], pts[0])]
    for a, b in segs:
        x0 = max(int(np.floor(min(a[0], b[0]) - reach)), 0)
        y0 = max(int(np.floor(min(a[1], b[1]) - reach)), 0)
        x1 = min(int(np.ceil(max(a[0], b[0]) + reach)) + 1, w)
        y1 = min(int(np.ceil(max(a[1], b[1]) + reach)) + 1, h)
        if x0 >= x1 or y0 >= y1:
            continue
        px = np.arange(x0, x1, dtype=np.float64)[None, :] + 0.5 - a[0]
        py = np.arange(y0, y1, dtype=np.float64)[:, None] + 0.5 - a[1]
        dx, dy = b[0] - a[0], b[1] - a[1]
        length2 = dx * dx + dy * dy
        t = np.clip((px * dx + py * dy) / length2, 0.0, 1.0) if length2 > 0 else np.zeros((1, 1))
        ex, ey = px - t * dx, py - t * dy
        c = np.clip(0.5 + r - np.sqrt(ex * ex + ey * ey), 0.0, 1.0)
        np.maximum(cover[y0:y1, x0:x1], c, out=cover[y0:y1, x0:x1])
    if closed:
        inside = np.zeros((h, w), dtype=bool)
        cx = np.arange(w, dtype=np.float64) + 0.5
        cy = np.arange(h, dtype=np.float64) + 0.5
        for a, b in segs:
            if a[1] == b[1]:
                continue  # a horizontal edge crosses no row of centres' half-lines
            lo, hi = (a, b) if a[1] < b[1] else (b, a)
            rows = (cy >= lo[1]) & (cy < hi[1])  # half-open: a shared vertex counts once
            if not rows.any():
                continue
            xs = lo[0] + (cy[rows] - lo[1]) * (hi[0] - lo[0]) / (hi[1] - lo[1])
            inside[rows] ^= cx[None, :] < xs[:, None]
        cover[inside] = 1.0  # the interior is at least width / 2 >= 1.5 px from the band's edge
    return cover


def coverage_iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.maximum(a, b).sum()
    return float(np.minimum(a, b).sum() / union) if union > 0 else 0.0


def manifold_ious(gt_pts: np.ndarray, preds: list[np.ndarray], manifold: str, width: float,
                  limit: float) -> list[float]:
    """IoU of the ground-truth manifold's region with each predicted one's (coordinates
    clipped to [-limit, 2 * limit]); the ground truth is rasterized once."""
    gt_pts = np.clip(gt_pts, -limit, 2 * limit)
    preds = [np.clip(p, -limit, 2 * limit) for p in preds]
    allp = np.concatenate([gt_pts, *preds])
    lo = np.floor(allp.min(axis=0) - width - 1).astype(int)
    hi = np.ceil(allp.max(axis=0) + width + 1).astype(int)
    size = (int(hi[0] - lo[0]), int(hi[1] - lo[1]))
    a = rasterize(gt_pts, manifold, width, (lo[0], lo[1]), size)
    return [coverage_iou(a, rasterize(p, manifold, width, (lo[0], lo[1]), size)) for p in preds]


def manifold_iou(gt_pts: np.ndarray, pred_pts: np.ndarray, manifold: str, width: float,
                 limit: float) -> float:
    """IoU of two manifolds' regions."""
    return manifold_ious(gt_pts, [pred_pts], manifold, width, limit)[0]


def _box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[D, 4] x [G, 4] xywh boxes -> IoU [D, G]."""
    ax2, ay2 = a[:, 0] + a[:, 2], a[:, 1] + a[:, 3]
    bx2, by2 = b[:, 0] + b[:, 2], b[:, 1] + b[:, 3]
    iw = np.clip(np.minimum(ax2[:, None], bx2[None]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
    ih = np.clip(np.minimum(ay2[:, None], by2[None]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
    inter = iw * ih
    union = (a[:, 2] * a[:, 3])[:, None] + (b[:, 2] * b[:, 3])[None] - inter
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(union > 0, inter / union, 0.0)


def _oks(pred_kp: np.ndarray, gts: list[dict], sigma: float) -> np.ndarray:
    var = (2 * sigma) ** 2
    out = np.zeros(len(gts))
    for j, g in enumerate(gts):
        kg = np.asarray(g["keypoints"], float).reshape(-1, 3)
        vis = kg[:, 2] > 0
        if vis.any():
            e = ((pred_kp[:, :2] - kg[:, :2]) ** 2).sum(1) / var / (g["area"] + np.spacing(1)) / 2
            out[j] = np.exp(-e[vis]).mean()
    return out


def match(gt: GroundTruth, records: list[dict], class_agnostic: bool) -> list[Pair]:
    """One-to-one greedy matching by score, per image (and category unless class-agnostic)."""
    by_image_gt: dict[int, list[dict]] = {}
    for a in gt.coco["annotations"]:
        by_image_gt.setdefault(a["image_id"], []).append(a)
    by_image_pred: dict[int, list[dict]] = {}
    for r in records:
        by_image_pred.setdefault(r["image_id"], []).append(r)
    pairs = []
    for image_id, preds in by_image_pred.items():
        gts = by_image_gt.get(image_id, [])
        if not gts:
            continue
        preds = sorted(preds, key=lambda r: (-r["score"], r["_index"]))
        sim = np.zeros((len(preds), len(gts)))
        with_mask = [i for i, p in enumerate(preds) if "segmentation" in p]
        if with_mask:
            sim[with_mask] = mask_utils.iou([preds[i]["segmentation"] for i in with_mask],
                                            [g["segmentation"] for g in gts], [0] * len(gts))
        with_box = [i for i, p in enumerate(preds) if "segmentation" not in p and "bbox" in p]
        if with_box:
            sim[with_box] = _box_iou(np.array([preds[i]["bbox"] for i in with_box]),
                                     np.array([g["bbox"] for g in gts], float))
        for i, p in enumerate(preds):
            if "segmentation" not in p and "bbox" not in p:
                sim[i] = _oks(np.asarray(p["keypoints"]).reshape(-1, 3), gts, gt.oks_sigma)
        if not class_agnostic:
            same = np.array([[p["category_id"] == g["category_id"] for g in gts] for p in preds])
            sim = np.where(same, sim, 0.0)
        taken = np.zeros(len(gts), dtype=bool)
        for i, p in enumerate(preds):
            s = np.where(taken, -1.0, sim[i])
            j = int(np.argmax(s))
            if s[j] >= MATCH_THRESHOLD:
                taken[j] = True
                pairs.append(Pair(gts[j], p, gts[j]["category_id"]))
    return pairs


def pair_metrics(gt: GroundTruth, pair: Pair) -> dict | None:
    """IoU_clip, IoU_full (fractions), dist, dist_sym (px) of one matched pair with keypoints."""
    if "keypoints" not in pair.pred:
        return None
    cat = gt.categories[pair.category_id]
    kg = np.asarray(pair.gt["keypoints"], float).reshape(-1, 3)
    k = int((kg[:, 2] > 0).sum())
    kp3 = np.asarray(pair.pred["keypoints"], float).reshape(-1, 3)
    kp = kp3[:, :2]
    full = kp[kp3[:, 2] != 0] if (kp3[:, 2] != 0).sum() >= 2 else kp
    g = kg[:k, :2]
    w = line_width(pair.gt["bbox"])
    image = gt.images[pair.gt["image_id"]]
    limit = float(max(image["width"], image["height"]))
    manifold = cat.get("manifold", "line")
    dist = np.linalg.norm(kp[:k] - g, axis=1).mean()
    dist_sym = min(np.linalg.norm(kp[list(perm)] - g, axis=1).mean()
                   for perm in gt.permutations(pair.category_id))
    if len(full) == k and np.array_equal(full, kp[:k]):
        iou_clip = iou_full = manifold_iou(g, full, manifold, w, limit)
    else:
        iou_clip, iou_full = manifold_ious(g, [kp[:k], full], manifold, w, limit)
    return {"iou_clip": iou_clip, "iou_full": iou_full,
            "dist": float(dist), "dist_sym": float(dist_sym)}


def closest_set_distances(gt: GroundTruth, records: list[dict]) -> list[tuple[int, float]]:
    """mDist_paper's terms: for every prediction with keypoints on an image with ground truth,
    (the nearest ground truth's category, the mean distance of predicted keypoint i to its
    keypoint i over its k existing ones), the nearest being the one where that mean is least."""
    sets: dict[int, list[tuple[int, np.ndarray]]] = {}
    for a in gt.coco["annotations"]:
        kg = np.asarray(a["keypoints"], float).reshape(-1, 3)
        sets.setdefault(a["image_id"], []).append((a["category_id"], kg[kg[:, 2] > 0, :2]))
    out = []
    for r in records:
        if "keypoints" not in r or r["image_id"] not in sets:
            continue
        kp = np.asarray(r["keypoints"], float).reshape(-1, 3)[:, :2]
        best = min(((np.linalg.norm(kp[: len(g)] - g, axis=1).mean(), c) for c, g in sets[r["image_id"]]
                    if len(g)), default=None)
        if best is not None:
            out.append((best[1], float(best[0])))
    return out
