"""Grasp-manifold metrics over matched pairs (docs/METRICS.md).

Matching (metric 1.4): per image (and per category unless class-agnostic), each prediction is of
the ground-truth object it overlaps most, if that overlap is >= 0.5: mask IoU when the
prediction has a mask, else box IoU when it has a box, else OKS (ties: the first object in the
file). That depends on the prediction and the ground truth alone, never on the other
predictions. An object's *candidate* is the highest-scored of the predictions of it (equal
scores: the records' canonical order); the others are false positives. The pairs (object,
candidate) serve every figure: matched, IoU, mDist and AP_manifold.
Each matched pair with predicted keypoints gives
- IoU_clip / IoU_full: the IoU of both manifolds' regions (the points within w / 2 of the
  polyline through the keypoints in order, w = max(3, round(0.1 * sqrt(w_box * h_box))) px from
  the ground-truth box, plus the polygon's interior for surfaces; areas from the geometry, see
  score/region.py); "clip" uses the first k predicted keypoints (k = the ground truth's
  existing ones), "full" all K, except those the prediction itself flags absent (v = 0; fewer
  than 2 present: an empty region, IoU_full 0);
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
from graspme_bench.score.region import ious as region_ious
from graspme_bench.score.region import region
from graspme_bench.score.region import regions as regions_of
from graspme_bench.score.validate import float_rows

MATCH_THRESHOLD = 0.5


@dataclass
class Pair:
    gt: dict
    pred: dict
    category_id: int  # the ground truth's


def line_width(gt_bbox: list[float]) -> int:
    return max(3, round(0.1 * math.sqrt(max(gt_bbox[2], 0.0) * max(gt_bbox[3], 0.0))))


def manifold_ious(gt_pts: np.ndarray, preds: list[np.ndarray], manifold: str, width: float,
                  limit: float) -> list[float]:
    """IoU of the ground-truth manifold's region with each predicted one's (coordinates
    clipped to region.keypoint_bound(limit)); the ground truth's region is made once."""
    g = region(gt_pts, manifold, width, limit)
    return region_ious([g] * len(preds), regions_of([(p, manifold, width, limit) for p in preds])).tolist()


def manifold_iou(gt_pts: np.ndarray, pred_pts: np.ndarray, manifold: str, width: float,
                 limit: float) -> float:
    """IoU of two manifolds' regions."""
    return manifold_ious(gt_pts, [pred_pts], manifold, width, limit)[0]


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[D, 4] x [G, 4] xywh boxes -> IoU [D, G]."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # boxes of 1e308 px
        ax2, ay2 = a[:, 0] + a[:, 2], a[:, 1] + a[:, 3]
        bx2, by2 = b[:, 0] + b[:, 2], b[:, 1] + b[:, 3]
        iw = np.clip(np.minimum(ax2[:, None], bx2[None]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
        ih = np.clip(np.minimum(ay2[:, None], by2[None]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
        inter = iw * ih
        union = (a[:, 2] * a[:, 3])[:, None] + (b[:, 2] * b[:, 3])[None] - inter
        iou = np.where(union > 0, inter / union, 0.0)
    return np.where(np.isfinite(iou), iou, 0.0)  # a box of infinite area overlaps nothing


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


def match(gt: GroundTruth, records: list[dict], class_agnostic: bool,
          mask_ious: dict | None = None, ious_class_agnostic: bool | None = None) -> list[Pair]:
    """The pairs (object, candidate), per image (and category unless class-agnostic): each
    record is of the object it overlaps most (>= 0.5), and an object's candidate is the first of
    its records in order of score (`_assign`). `records`: validated, in canonical order.
    `mask_ious`: the segm evaluation's IoUs (coco.evaluate's keep_ious, of these records, scored
    class-agnostic if `ious_class_agnostic`, by default as `class_agnostic`), used when every
    record has a mask, instead of computing them again: class-agnostic IoUs serve a per-class
    matching too (the pairs of other categories set to 0), per-class ones only a per-class one."""
    by_image_pred: dict[int, list[dict]] = {}
    for r in records:
        by_image_pred.setdefault(r["image_id"], []).append(r)
    kept_agnostic = class_agnostic if ious_class_agnostic is None else ious_class_agnostic
    if (mask_ious is not None and all("segmentation" in r for r in records)
            and (kept_agnostic or not class_agnostic)
            and not any(a.get("iscrowd", 0) for a in gt.coco["annotations"])):
        return _match_by_kept_ious(gt, records, mask_ious, by_image_pred,
                                   same_class=kept_agnostic and not class_agnostic)
    by_image_gt: dict[int, list[dict]] = {}
    for a in gt.coco["annotations"]:
        by_image_gt.setdefault(a["image_id"], []).append(a)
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
            sim[with_box] = box_iou(np.array([preds[i]["bbox"] for i in with_box]),
                                     np.array([g["bbox"] for g in gts], float))
        for i, p in enumerate(preds):
            if "segmentation" not in p and "bbox" not in p:
                sim[i] = _oks(np.asarray(p["keypoints"]).reshape(-1, 3), gts, gt.oks_sigma)
        if not class_agnostic:
            same = np.array([[p["category_id"] == g["category_id"] for g in gts] for p in preds])
            sim = np.where(same, sim, 0.0)
        pairs += [Pair(gts[j], preds[i], gts[j]["category_id"]) for i, j in _assign(sim)]
    return pairs


def _assign(sim: np.ndarray) -> list[tuple[int, int]]:
    """(row, column) pairs, in row order: each row is of the column it overlaps most (the first
    on a tie) if that overlap is >= MATCH_THRESHOLD, whatever the other rows are; a column's
    pair is its first such row (rows come in order of score, canonical among equal scores), the
    later ones are of that column but false positives. So a row's column never depends on the
    other rows (metric 1.3's greedy matching let a row take the next column when its best was
    taken, and an added record could so move another one onto a different object)."""
    if sim.size == 0:
        return []
    sim = np.where(np.isnan(sim), 0.0, sim)
    best = np.argmax(sim, axis=1)  # the first largest
    rows = np.flatnonzero(sim[np.arange(len(sim)), best] >= MATCH_THRESHOLD)
    _, first = np.unique(best[rows], return_index=True)  # each column's first row
    return [(int(i), int(best[i])) for i in np.sort(rows[first])]


def _match_by_kept_ious(gt: GroundTruth, records: list[dict], kept: dict,
                        by_image_pred: dict[int, list[dict]], same_class: bool = False) -> list[Pair]:
    """The matching from COCOeval's mask IoUs of each (image, category): a detection can only
    be of ground truth of its category (or of any, class-agnostic, one group per image), so the
    matching of an image is that of each group on its own. The columns are put in the
    image's ground-truth order (ties go to the first, as above), the rows are in order of score
    (as above: COCOeval sorts stably by score, records in file order), and each image's pairs
    in the order of their detections, as above. `same_class`: the IoUs are class-agnostic and
    the matching per class (a pair of different categories counts 0)."""
    ann = {a["id"]: a for a in gt.coco["annotations"]}
    order = {a["id"]: n for n, a in enumerate(gt.coco["annotations"])}
    found: dict[int, list[tuple[int, dict, dict]]] = {}
    for (image_id, _), (gt_ids, dt_ids, ious) in kept.items():
        cols = sorted(range(len(gt_ids)), key=lambda c: order[gt_ids[c]])
        sim = ious[:, cols]
        if same_class:
            same = (np.array([records[d - 1]["category_id"] for d in dt_ids])[:, None]
                    == np.array([ann[gt_ids[c]]["category_id"] for c in cols])[None, :])
            sim = np.where(same, sim, 0.0)
        for i, j in _assign(sim):
            r = records[dt_ids[i] - 1]  # detections are numbered from 1, in record order
            found.setdefault(int(image_id), []).append((r["_index"], r, ann[gt_ids[cols[j]]]))
    pairs = []
    for image_id in by_image_pred:
        for _, r, g in sorted(found.get(image_id, ()), key=lambda t: (-t[1]["score"], t[0])):
            pairs.append(Pair(g, r, g["category_id"]))
    return pairs


def pair_points(gt_ann: dict, pred: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """A pair's manifolds: the ground truth's k existing keypoints [k, 2], the prediction's first
    k ("clip") and its keypoints but those it flags absent, v = 0 ("full"; None, an empty
    region, when fewer than 2 are present: absent keypoints are never drawn)."""
    kg = np.asarray(gt_ann["keypoints"], float).reshape(-1, 3)
    k = int((kg[:, 2] > 0).sum())
    kp3 = np.asarray(pred["keypoints"], float).reshape(-1, 3)
    flagged = kp3[:, 2] != 0
    full = kp3[flagged, :2] if flagged.sum() >= 2 else None
    return kg[:k, :2], kp3[:k, :2], full


def pair_metrics(gt: GroundTruth, pair: Pair, regions: dict | None = None) -> dict | None:
    """IoU_clip, IoU_full (fractions), dist, dist_sym (px) of one matched pair with keypoints
    (None without, or for an object without keypoints: there is no manifold to compare).
    `regions`: the ground truth's regions made so far, by annotation id (filled in)."""
    return pairs_metrics(gt, [pair], regions)[0]


def pairs_metrics(gt: GroundTruth, pairs: list[Pair], regions: dict | None = None) -> list[dict | None]:
    """pair_metrics of many pairs, their regions made and intersected in one GEOS call a kind."""
    made = regions if regions is not None else {}
    out: list[dict | None] = [None] * len(pairs)
    todo = []  # (pair index, ground truth id, clip, full, manifold, width, limit)
    for n, pair in enumerate(pairs):
        if "keypoints" not in pair.pred:
            continue
        g, clip, full = pair_points(pair.gt, pair.pred)
        if len(g) == 0:
            continue
        kp = np.asarray(pair.pred["keypoints"], float).reshape(-1, 3)[:, :2]
        dist = np.linalg.norm(clip - g, axis=1).mean()
        dist_sym = min(np.linalg.norm(kp[list(perm)] - g, axis=1).mean()
                       for perm in gt.permutations(pair.category_id))
        out[n] = {"dist": float(dist), "dist_sym": float(dist_sym)}
        image = gt.images[pair.gt["image_id"]]
        limit = float(max(image["width"], image["height"]))
        manifold = gt.categories[pair.category_id].get("manifold", "line")
        todo.append((n, pair.gt["id"], g, clip, full, manifold, line_width(pair.gt["bbox"]), limit))
    new = {t[1]: t for t in todo if t[1] not in made}
    for gid, geom in zip(new, regions_of([(t[2], t[5], t[6], t[7]) for t in new.values()]), strict=True):
        made[gid] = geom
    gts = [made[t[1]] for t in todo]
    clip_iou = region_ious(gts, regions_of([(t[3], t[5], t[6], t[7]) for t in todo]))
    # the full manifold: through the keypoints the prediction does not flag absent
    other = [i for i, t in enumerate(todo) if t[4] is not None
             and not (len(t[4]) == len(t[3]) and np.array_equal(t[4], t[3]))]
    full_iou = np.where([t[4] is None for t in todo], 0.0, clip_iou)
    if other:
        full_iou[other] = region_ious([gts[i] for i in other],
                                      regions_of([(todo[i][4], *todo[i][5:]) for i in other]))
    for t, c, f in zip(todo, clip_iou.tolist(), full_iou.tolist(), strict=True):
        out[t[0]].update(iou_clip=c, iou_full=f)
    return out


def closest_set_distances(gt: GroundTruth, records: list[dict]) -> list[tuple[int, float] | None]:
    """mDist_paper's terms, one per record (None for a record without keypoints or on an image
    without ground truth): (the nearest ground truth's category, the mean distance of predicted
    keypoint i to its keypoint i over its k existing ones), the nearest being the one where that
    mean is least (the first such object in the file on a tie)."""
    sets: dict[int, list[tuple[int, np.ndarray]]] = {}
    for a in gt.coco["annotations"]:
        kg = np.asarray(a["keypoints"], float).reshape(-1, 3)
        if (kg[:, 2] > 0).any():
            sets.setdefault(a["image_id"], []).append((a["category_id"], kg[kg[:, 2] > 0, :2]))
    by_image: dict[int, list[int]] = {}
    for i, r in enumerate(records):
        if "keypoints" in r and r["image_id"] in sets:
            by_image.setdefault(r["image_id"], []).append(i)
    out: dict[int, tuple[int, float]] = {}
    for image_id, idx in by_image.items():
        kp = float_rows([records[i]["keypoints"] for i in idx]).reshape(len(idx), -1, 3)[:, :, :2]
        objs = sets[image_id]
        dist = np.stack([np.linalg.norm(kp[:, :len(g)] - g, axis=2).mean(axis=1) for _, g in objs], axis=1)
        best = np.argmin(dist, axis=1)  # the first least, as min() over the objects in order
        for row, i in enumerate(idx):
            out[i] = (objs[best[row]][0], float(dist[row, best[row]]))
    return [out.get(i) for i in range(len(records))]
