"""COCO AP with pycocotools' COCOeval, avoiding its traps (docs/METRICS.md):

- class-agnostic scoring maps every category to one, in ground truth and predictions alike
  (COCOeval's useCats=0 breaks keypoint evaluation);
- each task gets only the fields it scores: loadRes picks its branch from the first record,
  and a `bbox` there would set the area used for segm scoring;
- the keypoint sigmas are one value for every grasp keypoint (the split's oks_sigma);
- masks were checked against the image size before (COCOeval scores a mis-sized RLE as -1);
- AP_kp_sym takes, for each prediction and ground truth, the best OKS over the type's allowed
  keypoint permutations.
"""

from __future__ import annotations

import contextlib
import copy
import io

import numpy as np
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from graspme_bench.score.groundtruth import GroundTruth

AGNOSTIC_ID = 1


def gt_dataset(gt: GroundTruth, class_agnostic: bool) -> dict:
    d = {"info": gt.coco.get("info", {}), "images": gt.coco["images"],
         "annotations": copy.deepcopy(gt.coco["annotations"]), "categories": gt.coco["categories"]}
    if class_agnostic:
        for a in d["annotations"]:
            a["_type"] = a["category_id"]
            a["category_id"] = AGNOSTIC_ID
        d["categories"] = [{"id": AGNOSTIC_ID, "name": "object", "supercategory": "object",
                            "keypoints": gt.coco["categories"][0]["keypoints"], "skeleton": []}]
    return d


def _coco(dataset: dict) -> COCO:
    c = COCO()
    c.dataset = dataset
    with contextlib.redirect_stdout(io.StringIO()):
        c.createIndex()
    return c


class SymmetricCOCOeval(COCOeval):
    """COCOeval whose OKS is the maximum over each ground truth's allowed keypoint orders."""

    def __init__(self, *args, perms_of_gt: dict[int, list[list[int]]], **kwargs):
        super().__init__(*args, **kwargs)
        self.perms_of_gt = perms_of_gt

    def computeOks(self, imgId, catId):  # noqa: N802  (pycocotools' name)
        p = self.params
        gts, dts = self._gts[imgId, catId], self._dts[imgId, catId]
        inds = np.argsort([-d["score"] for d in dts], kind="mergesort")
        dts = [dts[i] for i in inds][: p.maxDets[-1]]
        if len(gts) == 0 or len(dts) == 0:
            return []
        var = (np.asarray(p.kpt_oks_sigmas) * 2) ** 2
        d = np.array([dt["keypoints"] for dt in dts], dtype=np.float64)  # [D, 3K]
        xd, yd = d[:, 0::3], d[:, 1::3]
        ious = np.zeros((len(dts), len(gts)))
        for j, g in enumerate(gts):
            kg = np.asarray(g["keypoints"], dtype=np.float64)
            xg, yg, vg = kg[0::3], kg[1::3], kg[2::3]
            vis = vg > 0
            area = g["area"] + np.spacing(1)
            if not vis.any():  # never scored: COCOeval ignores ground truth with no keypoints
                continue
            best = np.zeros(len(dts))
            for perm in self.perms_of_gt.get(g["id"], [list(range(len(xg)))]):
                order = list(perm) + list(range(len(perm), len(xg)))
                dx, dy = xd[:, order] - xg, yd[:, order] - yg
                e = (dx**2 + dy**2) / var / area / 2
                best = np.maximum(best, np.exp(-e[:, vis]).sum(axis=1) / vis.sum())
            ious[:, j] = best
        return ious


def evaluate(gt: GroundTruth, records: list[dict], iou_type: str, class_agnostic: bool,
             symmetric: bool = False) -> tuple[float | None, dict[int, float]]:
    """AP@[.5:.95] in percent (None when no record carries what `iou_type` needs) and the AP
    of each category (by ground-truth category id; {} when class-agnostic)."""
    field = {"bbox": "bbox", "segm": "segmentation", "keypoints": "keypoints"}[iou_type]
    dts = []
    for r in records:
        if field not in r:
            continue
        d = {"image_id": r["image_id"], "score": r["score"],
             "category_id": AGNOSTIC_ID if class_agnostic else r["category_id"], field: r[field]}
        dts.append(d)
    if not dts:
        return None, {}
    dataset = gt_dataset(gt, class_agnostic)
    coco_gt = _coco(dataset)
    with contextlib.redirect_stdout(io.StringIO()):
        coco_dt = coco_gt.loadRes(dts)
        if symmetric:
            perms = {a["id"]: gt.permutations(a.get("_type", a["category_id"])) for a in dataset["annotations"]}
            E = SymmetricCOCOeval(coco_gt, coco_dt, iou_type, perms_of_gt=perms)
        else:
            E = COCOeval(coco_gt, coco_dt, iou_type)
        if iou_type == "keypoints":
            E.params.kpt_oks_sigmas = np.full(gt.num_keypoints, gt.oks_sigma)
        E.evaluate()
        E.accumulate()
        E.summarize()
    per_cat = {}
    if not class_agnostic:
        prec = E.eval["precision"][:, :, :, 0, -1]  # [T, R, K], area "all", 100 detections
        for k, cid in enumerate(E.params.catIds):
            pk = prec[:, :, k]
            per_cat[cid] = float(np.mean(pk[pk > -1]) * 100) if (pk > -1).any() else None
    return max(0.0, float(E.stats[0]) * 100), per_cat
