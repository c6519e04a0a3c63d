"""AP_manifold: COCO-style average precision with the manifold IoU as the similarity
(docs/METRICS.md).

COCOeval's keypoint evaluation does everything but the similarity: per image and category
(one category when class-agnostic), detections in order of score (100 per image) are matched
greedily to ground truth at each threshold 0.50:0.05:0.95, and precision is accumulated over
101 recall points. The similarity of a detection and a ground-truth object is the IoU of their
manifolds' regions (score/region.py), the detection's first k keypoints against the object's k
existing ones, the width from the object's box: the IoU_clip of a matched pair. So it needs no
score threshold: a detection at a low score can only add recall after every higher one.
"""

from __future__ import annotations

import contextlib
import io

import numpy as np

from graspme_bench.score import coco
from graspme_bench.score.groundtruth import GroundTruth
from graspme_bench.score.manifold import line_width
from graspme_bench.score.region import Patch, patch, patch_iou

MAX_DETS = 100


class _ManifoldSimilarity:
    """computeOks replaced by the manifold IoU of every detection with every ground truth."""

    gt_info: dict[int, tuple[np.ndarray, str, float, float]]  # ann id -> points, manifold, width, limit

    def computeOks(self, imgId, catId):  # noqa: N802, N803  (COCOeval's names)
        gts, dts = self._gt_dt(imgId, catId)
        inds = np.argsort([-d["score"] for d in dts], kind="mergesort")
        dts = [dts[i] for i in inds][:MAX_DETS]
        if len(gts) == 0 or len(dts) == 0:
            return []
        ious = np.zeros((len(dts), len(gts)))
        kps = np.array([np.asarray(d["keypoints"], dtype=np.float64).reshape(-1, 3)[:, :2] for d in dts])
        made: dict[tuple[int, int, str, float], Patch] = {}  # a detection's patch per (k, manifold, width)
        for j, g in enumerate(gts):
            info = self.gt_info.get(g["id"])
            if info is None:  # no keypoints: never scored (COCOeval ignores it too)
                continue
            pts, manifold, width, limit = info
            k = len(pts)
            gp = patch(pts, manifold, width, limit)
            mine = np.clip(kps[:, :k], -limit, 2 * limit)  # [D, k, 2], as patch() clips them
            near = _may_reach_half(mine, np.clip(pts, -limit, 2 * limit), width, gp.area)
            for i in np.flatnonzero(near):
                key = (int(i), k, manifold, width)
                if key not in made:
                    made[key] = patch(mine[i], manifold, width, limit)
                ious[i, j] = patch_iou(gp, made[key])
        return ious


def _may_reach_half(dets: np.ndarray, gt: np.ndarray, width: float, gt_area: float) -> np.ndarray:
    """Which detections' regions ([D, k, 2] points) can have an IoU >= 0.5 with the ground
    truth's (its points [k, 2], coverage `gt_area`). COCOeval's thresholds start at 0.5, so an
    IoU below it matches at none and counts as 0: skipping those is exact. A pixel is covered
    only within width / 2 + 0.5 of a polyline, so the intersection lies in the two point boxes
    widened by that much, and holds at most (Lx + 1)(Ly + 1) pixel centres; IoU <= I / gt_area."""
    reach = width / 2 + 0.5
    lo = np.maximum(dets.min(axis=1), gt.min(axis=0)) - reach
    hi = np.minimum(dets.max(axis=1), gt.max(axis=0)) + reach
    span = hi - lo
    bound = np.where((span > 0).all(axis=1), np.prod(np.floor(np.clip(span, 0, None)) + 1, axis=1), 0.0)
    return bound >= 0.5 * gt_area


def _gt_info(gt: GroundTruth) -> dict[int, tuple[np.ndarray, str, float, float]]:
    out = {}
    for a in gt.coco["annotations"]:
        kg = np.asarray(a["keypoints"], dtype=np.float64).reshape(-1, 3)
        k = int((kg[:, 2] > 0).sum())
        if k == 0:
            continue
        image = gt.images[a["image_id"]]
        manifold = gt.categories[a["category_id"]].get("manifold", "line")
        out[a["id"]] = (kg[:k, :2], manifold, float(line_width(a["bbox"])),
                        float(max(image["width"], image["height"])))
    return out


def _evaluator(backend: str, coco_gt, coco_dt, info):
    E = coco.with_similarity(_ManifoldSimilarity, backend, coco_gt, coco_dt, "keypoints")
    E.gt_info = info
    E.params.maxDets = [MAX_DETS]
    return E


def ap_manifold(gt: GroundTruth, records: list[dict], class_agnostic: bool,
                backend: str | None = None) -> tuple[float | None, dict]:
    """AP_manifold in percent (None when no record has keypoints) and per category (by
    ground-truth category id; {} when class-agnostic)."""
    backend = coco.backend_name(backend)
    dts = [{"image_id": r["image_id"], "score": r["score"], "keypoints": r["keypoints"],
            "category_id": coco.AGNOSTIC_ID if class_agnostic else r["category_id"]}
           for r in records if "keypoints" in r]
    if not dts:
        return None, {}
    dataset = coco.gt_dataset(gt, class_agnostic)
    with contextlib.redirect_stdout(io.StringIO()):
        coco_gt = coco._coco(dataset, backend)
        coco_dt = coco._load_results(coco_gt, dts, "keypoints", backend)
        E = _evaluator(backend, coco_gt, coco_dt, _gt_info(gt))
        E.evaluate()
        E.accumulate()
    prec = np.asarray(E.eval["precision"])[:, :, :, 0, -1]  # [T, R, K], area "all", 100 detections
    ap = float(np.mean(prec[prec > -1]) * 100) if (prec > -1).any() else 0.0
    per_cat = {}
    if not class_agnostic:
        for k, cid in enumerate(E.params.catIds):
            pk = prec[:, :, k]
            per_cat[int(cid)] = float(np.mean(pk[pk > -1]) * 100) if (pk > -1).any() else None
    return ap, per_cat
