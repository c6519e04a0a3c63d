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
from graspme_bench.score.manifold import Pair, ious_of_pair, line_width, pair_points
from graspme_bench.score.region import Patch, patch, patch_iou
from graspme_bench.score.validate import float_rows

MAX_DETS = 100


class _ManifoldSimilarity:
    """computeOks replaced by the manifold IoU of every detection with every ground truth."""

    gt_info: dict[int, tuple[np.ndarray, str, float, float]]  # ann id -> points, manifold, width, limit
    # the matched pairs whose IoUs are wanted (ann id -> (dt id, record)), and those IoUs
    pairs: dict[int, tuple[int, dict]]
    pair_results: dict[int, tuple[float, float]]

    def computeOks(self, imgId, catId):  # noqa: N802, N803  (COCOeval's names)
        gts, dts = self._gt_dt(imgId, catId)
        inds = np.argsort([-d["score"] for d in dts], kind="mergesort")
        dts = [dts[i] for i in inds][:MAX_DETS]
        if len(gts) == 0 or len(dts) == 0:
            return []
        ious = np.zeros((len(dts), len(gts)))
        kps = float_rows([d["keypoints"] for d in dts]).reshape(len(dts), -1, 3)[:, :, :2]
        made: dict[tuple[int, int, str, float], Patch] = {}  # a detection's patch per (k, manifold, width)
        for j, g in enumerate(gts):
            info = self.gt_info.get(g["id"])
            if info is None:  # no keypoints: never scored (COCOeval ignores it too)
                continue
            pts, manifold, width, limit = info
            k = len(pts)
            gp = patch(pts, manifold, width, limit)
            mine = np.minimum(np.maximum(kps[:, :k], -limit), 2 * limit)  # [D, k, 2], as patch() clips
            near = _may_reach_half(mine, gp, width)
            for i in np.flatnonzero(near):
                key = (int(i), k, manifold, width)
                if key not in made:
                    made[key] = patch(mine[i], manifold, width, limit)
                ious[i, j] = patch_iou(gp, made[key])
            if g["id"] in self.pairs:  # the matched pair's IoUs while its patches are at hand
                dt_id, rec = self.pairs[g["id"]]
                i = next((i for i, d in enumerate(dts) if d["id"] == dt_id), None)
                _, clip, full = pair_points(g, rec)
                self.pair_results[g["id"]] = ious_of_pair(gp, clip, full, manifold, width, limit,
                                                    made.get((i, k, manifold, width)))
        return ious


def _may_reach_half(dets: np.ndarray, gp: Patch, width: float) -> np.ndarray:
    """Which detections' regions ([D, k, 2] points) can have an IoU >= 0.5 with the ground
    truth's patch `gp`. COCOeval's thresholds start at 0.5, so an IoU below it matches at none
    and counts as 0: skipping those is exact. A detection covers no pixel farther than
    width / 2 + 0.5 from its points' box, so the intersection is at most the ground truth's
    coverage inside that widened box (a summed-area table gives it), and the union at least
    the ground truth's area: IoU <= that coverage / the ground truth's area."""
    reach = width / 2 + 0.5
    h, w = gp.cover.shape
    # pixel columns [x0, x1) and rows [y0, y1) of the patch that the detection may cover; x and
    # y together, as ufuncs (np.clip's wrapper costs more than the work on a few hundred values)
    origin, size = np.array([gp.x0, gp.y0]), np.array([w, h])
    lo = np.floor(dets.min(axis=1) - reach).astype(np.int64) - origin
    hi = np.ceil(dets.max(axis=1) + reach).astype(np.int64) + 1 - origin
    np.minimum(np.maximum(lo, 0, out=lo), size, out=lo)
    np.minimum(np.maximum(hi, 0, out=hi), size, out=hi)
    x0, y0, x1, y1 = lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1]
    # a margin for the sums' rounding: an IoU of exactly 0.5 is matched at 0.5
    need = (0.5 - 1e-9) * gp.area
    near = (x1 - x0) * (y1 - y0) >= need  # each pixel's coverage is at most 1
    if near.any():
        table = np.zeros((h + 1, w + 1))
        table[1:, 1:] = gp.cover.cumsum(0).cumsum(1)
        i = np.flatnonzero(near)
        inside = table[y1[i], x1[i]] - table[y0[i], x1[i]] - table[y1[i], x0[i]] + table[y0[i], x0[i]]
        near[i] = inside >= need
    return near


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


def _evaluator(backend: str, coco_gt, coco_dt, info, pairs, prepared: dict | None = None):
    E = coco.with_similarity(_ManifoldSimilarity, backend, coco_gt, coco_dt, "keypoints",
                             prepared=prepared)
    E.gt_info, E.pairs, E.pair_results = info, pairs, {}
    E.params.maxDets = [MAX_DETS]
    coco.only_what_ap_reads(E.params)
    return E


def ap_manifold(gt: GroundTruth, records: list[dict], class_agnostic: bool,
                backend: str | None = None, pairs: list[Pair] = (),
                pair_ious: dict | None = None, given: coco.Inputs | None = None) -> tuple[float | None, dict]:
    """AP_manifold in percent (None when no record has keypoints) and per category (by
    ground-truth category id; {} when class-agnostic). `pair_ious`, if given, is filled with
    (IoU_clip, IoU_full) of the matched `pairs` (by ground-truth id) whose patches this pass
    made anyway: each manifold is rasterized once for both. `given`: the keypoints' coco.inputs,
    made already."""
    backend = coco.backend_name(backend)
    made = given or coco.inputs(gt, records, "keypoints", class_agnostic, backend)
    if made is None:
        return None, {}
    # the detections as COCO holds them: numbered from 1 in the order of the records with keypoints
    dt_id = {id(r): n + 1 for n, r in enumerate(r for r in records if "keypoints" in r)}
    wanted = {p.gt["id"]: (dt_id[id(p.pred)], p.pred) for p in pairs if id(p.pred) in dt_id}
    with contextlib.redirect_stdout(io.StringIO()):
        E = _evaluator(backend, made.coco_gt, made.coco_dt, _gt_info(gt), wanted, made.prepared)
        E.evaluate()
        E.accumulate()
    if pair_ious is not None:
        pair_ious.update(E.pair_results)
    prec = np.asarray(E.eval["precision"])[:, :, :, 0, -1]  # [T, R, K], area "all", 100 detections
    ap = float(np.mean(prec[prec > -1]) * 100) if (prec > -1).any() else 0.0
    per_cat = {}
    if not class_agnostic:
        for k, cid in enumerate(E.params.catIds):
            pk = prec[:, :, k]
            per_cat[int(cid)] = float(np.mean(pk[pk > -1]) * 100) if (pk > -1).any() else None
    return ap, per_cat
