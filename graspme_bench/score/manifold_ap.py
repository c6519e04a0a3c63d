"""AP_manifold: average precision of the grasp manifolds, with each detection's object decided
by that detection alone (docs/METRICS.md).

Which object a record is of is decided by the matching of every figure (score/manifold.py
`match`, metric 1.4: per image, and per category unless class-agnostic, the object its mask,
else box, else keypoints overlap most, at least 0.5, whatever the other records are), and each
object's candidate is the highest-scored of its records. The detections are the records with
keypoints. The manifold IoU of a candidate's pair (its IoU_clip) decides, at each threshold t of
0.50:0.05:0.95, whether it is a true positive (IoU >= t) or a false positive; every other
detection (of no object, or of an object whose candidate is another record) is a false positive
at every threshold. Precision over recall is then accumulated as COCOeval does (detections of
all images in order of score, precision made monotone, read at 101 recall points, averaged over
thresholds and categories).

So a record cannot move another one to a different object (metric 1.3's greedy matching let a
duplicate take a neighbour and push the original onto the object it carried the keypoints of),
no detection can be re-matched at a higher threshold where the candidate failed (COCO's own
keypoint AP allows it), and an added record raises the figure only by becoming its object's
candidate: then by at most what putting it in the old candidate's place gives
(tests/test_score_imperfect.py and tests/test_score_additions.py try).
"""

from __future__ import annotations

import numpy as np

from graspme_bench.score.groundtruth import GroundTruth
from graspme_bench.score.manifold import Pair

IOU_THRESHOLDS = np.linspace(0.5, 0.95, 10)  # COCOeval's iouThrs
RECALL_POINTS = np.linspace(0.0, 1.0, 101)  # COCOeval's recThrs
_ALL = -1  # the one group when class-agnostic


def manifold_ap_from_pairs(gt: GroundTruth, records: list[dict], pairs: list[Pair], ious: dict,
                           class_agnostic: bool) -> tuple[float | None, dict]:
    """AP_manifold in percent (None when no record has keypoints) and per category (by category
    id; None for a category without objects; {} when class-agnostic).

    `records`: the validated records (canonical order); those with keypoints are the detections.
    `pairs`: the matching of the records (manifold.match with the same class_agnostic); a pair
    whose record has no keypoints leaves its object without a true positive;
    `ious[(record _index, ground-truth id)]`: each pair's manifold IoU (IoU_clip)."""
    dets = [r for r in records if "keypoints" in r]
    if not dets:
        return None, {}
    n = len(dets)
    score = np.fromiter((r["score"] for r in dets), np.float64, n)
    order = np.fromiter((r["_index"] for r in dets), np.int64, n)
    cat = np.fromiter((r["category_id"] for r in dets), np.int64, n)
    iou = np.full(n, -1.0)  # of no object: below every threshold
    ignored = np.zeros(n, dtype=bool)
    position = {r["_index"]: i for i, r in enumerate(dets)}
    for p in pairs:
        i = position.get(p.pred["_index"])
        if i is None:
            continue
        if any(v > 0 for v in p.gt["keypoints"][2::3]):
            iou[i] = ious[p.pred["_index"], p.gt["id"]]
        else:  # of an object without keypoints: neither true nor false (COCO ignores it)
            ignored[i] = True
    objects: dict[int, int] = {}  # group -> objects with keypoints (COCO ignores those without)
    for a in gt.coco["annotations"]:
        if any(v > 0 for v in a["keypoints"][2::3]):
            g = _ALL if class_agnostic else a["category_id"]
            objects[g] = objects.get(g, 0) + 1
    keys = [_ALL] if class_agnostic else sorted(gt.categories)
    per_group = {}
    for g in keys:
        mine = ~ignored if class_agnostic else ~ignored & (cat == g)
        per_group[g] = _ap(score[mine], order[mine], iou[mine], objects.get(g, 0))
    valid = [v for v in per_group.values() if v is not None]
    ap = float(np.mean(valid)) * 100 if valid else 0.0
    per_cat = {} if class_agnostic else {g: None if v is None else v * 100 for g, v in per_group.items()}
    return ap, per_cat


def _ap(score: np.ndarray, order: np.ndarray, iou: np.ndarray, n_objects: int) -> float | None:
    """COCOeval.accumulate for one group: the mean over thresholds and recall points of the
    interpolated precision (None without objects, as COCO's -1)."""
    if n_objects == 0:
        return None
    if len(score) == 0:
        return 0.0
    # COCO: each image's detections by score (stable), images in id order, then all of them by
    # score (mergesort): the records' canonical order (by image, then score) as the tie-break
    rank = np.lexsort((order, -score))
    tps = iou[rank][None, :] >= IOU_THRESHOLDS[:, None]  # [T, D]; a detection of no object has -1
    tp = np.cumsum(tps, axis=1).astype(np.float64)
    fp = np.cumsum(~tps, axis=1).astype(np.float64)
    rc = tp / n_objects
    pr = tp / (fp + tp + np.spacing(1))
    pr = np.maximum.accumulate(pr[:, ::-1], axis=1)[:, ::-1]  # COCO's "interpolated" precision
    total = 0.0
    for rc_t, pr_t in zip(rc, pr, strict=True):
        inds = np.searchsorted(rc_t, RECALL_POINTS, side="left")
        q = np.zeros(len(RECALL_POINTS))
        ok = inds < len(pr_t)
        q[ok] = pr_t[inds[ok]]
        total += q.mean()
    return total / len(IOU_THRESHOLDS)


def pair_ious(gt: GroundTruth, pairs: list[Pair], ious: dict | None = None,
              regions: dict | None = None) -> dict:
    """`ious` (or a new dict) with the manifold IoU (IoU_clip) of every pair whose detection has
    keypoints, keyed (record _index, ground-truth id); those already there are kept. `regions`:
    the ground truth's regions made so far (manifold.pair_metrics)."""
    from graspme_bench.score.manifold import pairs_metrics

    ious = {} if ious is None else ious
    todo = [p for p in pairs if "keypoints" in p.pred and (p.pred["_index"], p.gt["id"]) not in ious]
    for p, m in zip(todo, pairs_metrics(gt, todo, regions), strict=True):
        if m is not None:
            ious[p.pred["_index"], p.gt["id"]] = m["iou_clip"]
    return ious


def ap_manifold(gt: GroundTruth, records: list[dict], class_agnostic: bool,
                ious: dict | None = None) -> tuple[float | None, dict]:
    """AP_manifold of validated `records` from scratch: the records matched (manifold.match),
    their pairs' IoUs (taken from `ious` where there, else computed), the accumulation."""
    from graspme_bench.score.manifold import match

    if not any("keypoints" in r for r in records):
        return None, {}
    pairs = match(gt, records, class_agnostic)
    return manifold_ap_from_pairs(gt, records, pairs, pair_ious(gt, pairs, ious), class_agnostic)
