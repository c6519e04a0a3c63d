"""COCO AP with COCOeval, avoiding pycocotools' traps (docs/METRICS.md):

- class-agnostic scoring maps every category to one, in ground truth and predictions alike
  (COCOeval's useCats=0 breaks keypoint evaluation);
- each task gets only the fields it scores: loadRes picks its branch from the first record,
  and a `bbox` there would set the area used for segm scoring;
- the keypoint sigmas are one value for every grasp keypoint (the split's oks_sigma);
- masks were checked against the image size before (COCOeval scores a mis-sized RLE as -1);
- AP_kp_sym takes, for each prediction and ground truth, the best OKS over the type's allowed
  keypoint permutations.

Two backends give the same numbers (tests/test_score.py checks it): faster-coco-eval (the
default: pycocotools' algorithm with matching and accumulation in C++) and pycocotools itself
(`GRASPME_COCO_BACKEND=pycocotools`, the reference).
"""

from __future__ import annotations

import contextlib
import io
import os
from dataclasses import dataclass, field

import numpy as np
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from graspme_bench.errors import OptionError
from graspme_bench.score.groundtruth import GroundTruth
from graspme_bench.score.validate import float_rows

AGNOSTIC_ID = 1
BACKENDS = ("faster", "pycocotools")


def backend_name(name: str | None = None) -> str:
    name = name or os.environ.get("GRASPME_COCO_BACKEND")
    if name is None:
        try:
            import faster_coco_eval  # noqa: F401

            return "faster"
        except ImportError:
            return "pycocotools"
    if name not in BACKENDS:
        raise OptionError(f"unknown COCO backend {name!r} (GRASPME_COCO_BACKEND); "
                          f"known: {', '.join(BACKENDS)}")
    return name


def gt_dataset(gt: GroundTruth, class_agnostic: bool) -> dict:
    # Shallow copies: COCOeval only adds flags to an annotation's top level.
    d = {"info": gt.coco.get("info", {}), "images": gt.coco["images"],
         "annotations": [dict(a) for a in gt.coco["annotations"]], "categories": gt.coco["categories"]}
    if class_agnostic:
        for a in d["annotations"]:
            a["_type"] = a["category_id"]
            a["category_id"] = AGNOSTIC_ID
        d["categories"] = [{"id": AGNOSTIC_ID, "name": "object", "supercategory": "object",
                            "keypoints": gt.coco["categories"][0]["keypoints"], "skeleton": []}]
    return d


def _coco(dataset: dict, backend: str):
    if backend == "faster":
        from faster_coco_eval import COCO as FasterCOCO

        c = FasterCOCO()
    else:
        c = COCO()
    c.dataset = dataset
    with contextlib.redirect_stdout(io.StringIO()):
        c.createIndex()
    return c


def _load_results(coco_gt, records: list[dict], iou_type: str, backend: str, class_agnostic: bool):
    """What COCO.loadRes makes of the `records` for `iou_type`: each detection with only the
    task's field (a `bbox` beside a mask would set the area segm scores by), ids from 1, area,
    bbox and iscrowd as its branches compute them; the per-record work done in batches and
    each detection made in one step."""
    n = len(records)
    field = {"bbox": "bbox", "segm": "segmentation", "keypoints": "keypoints"}[iou_type]
    values = [r[field] for r in records]
    cats = [AGNOSTIC_ID] * n if class_agnostic else [r["category_id"] for r in records]
    if iou_type == "bbox":
        b = float_rows(values).reshape(n, 4)
        with np.errstate(over="ignore"):  # a box of 1e308 px: an infinite area, outside every range
            areas = (b[:, 2] * b[:, 3]).tolist()
        dts = [{"image_id": r["image_id"], "score": r["score"], "bbox": v, "category_id": c, "area": a,
                "id": i + 1, "iscrowd": 0}
               for i, (r, v, c, a) in enumerate(zip(records, values, cats, areas, strict=True))]
    elif iou_type == "segm":
        # pycocotools reads str counts as they are; in chunks: its batch calls overflow a uint8
        # counter past 255 masks
        areas, boxes = [], []
        for s in range(0, n, 255):
            areas += mask_utils.area(values[s:s + 255]).tolist()
            boxes += mask_utils.toBbox(values[s:s + 255]).tolist()
        dts = [{"image_id": r["image_id"], "score": r["score"], "segmentation": v, "category_id": c,
                "area": a, "bbox": bb, "id": i + 1, "iscrowd": 0}
               for i, (r, v, c, a, bb) in enumerate(zip(records, values, cats, areas, boxes, strict=True))]
    else:
        k = float_rows(values)
        x, y = k[:, 0::3], k[:, 1::3]
        x0, x1, y0, y1 = x.min(1), x.max(1), y.min(1), y.max(1)
        areas = ((x1 - x0) * (y1 - y0)).tolist()
        boxes = np.stack([x0, y0, x1 - x0, y1 - y0], axis=1).tolist()
        dts = [{"image_id": r["image_id"], "score": r["score"], "keypoints": v, "category_id": c,
                "area": a, "bbox": bb, "id": i + 1}
               for i, (r, v, c, a, bb) in enumerate(zip(records, values, cats, areas, boxes, strict=True))]
    return _coco({"info": coco_gt.dataset.get("info", {}), "images": coco_gt.dataset["images"],
                  "categories": coco_gt.dataset["categories"], "annotations": dts}, backend)


class _SymmetricOks:
    """computeOks as COCOeval's, but the maximum over each ground truth's keypoint orders."""

    perms_of_gt: dict[int, list[list[int]]]

    def computeOks(self, imgId, catId):  # noqa: N802, N803  (COCOeval's names)
        p = self.params
        gts, dts = self._gt_dt(imgId, catId)
        inds = np.argsort([-d["score"] for d in dts], kind="mergesort")
        dts = [dts[i] for i in inds][: p.maxDets[-1]]
        if len(gts) == 0 or len(dts) == 0:
            return []
        var = (np.asarray(p.kpt_oks_sigmas) * 2) ** 2
        d = float_rows([dt["keypoints"] for dt in dts])  # [D, 3K]
        xd, yd = d[:, 0::3], d[:, 1::3]
        ious = np.zeros((len(dts), len(gts)))
        for j, g in enumerate(gts):
            kg = np.asarray(g["keypoints"], dtype=np.float64)
            xg, yg, vg = kg[0::3], kg[1::3], kg[2::3]
            vis = vg > 0
            if not vis.any():  # never scored: COCOeval ignores ground truth with no keypoints
                continue
            area = g["area"] + np.spacing(1)
            best = np.zeros(len(dts))
            for perm in self.perms_of_gt.get(g["id"], [list(range(len(xg)))]):
                order = list(perm) + list(range(len(perm), len(xg)))
                e = ((xd[:, order] - xg) ** 2 + (yd[:, order] - yg) ** 2) / var / area / 2
                best = np.maximum(best, np.exp(-e[:, vis]).sum(axis=1) / vis.sum())
            ious[:, j] = best
        return ious


class _Plain:
    """No similarity of its own: COCO's."""


def with_similarity(mixin: type, backend: str, coco_gt, coco_dt, iou_type: str, sigmas=None,
                    prepared: dict | None = None):
    """COCOeval of `iou_type` (faster-coco-eval's or pycocotools') with `mixin` first among its
    bases: how AP_kp_sym replaces `computeOks` and keeps the rest of COCO's
    evaluation. The mixin reads an image's (ground truth, detections) through `_gt_dt`.
    `prepared` (faster-coco-eval): the inputs' native copies of ground truth and detections,
    made by the first evaluation that is handed this dict and taken as they are by the next."""
    if backend == "faster":
        from faster_coco_eval import COCOeval_faster

        class Faster(mixin, COCOeval_faster):
            def _gt_dt(self, imgId, catId):  # noqa: N803
                return self.gt_dataset.get(imgId, catId), self.dt_dataset.get(imgId, catId)

            def _prepare(self):
                # The same inputs, the same parameters but the similarity: the same copies. Making
                # them converts every record to C++ again, as much as a third of an evaluation.
                if prepared and prepared["key"] == (self.params.imgIds, self.params.catIds):
                    self.gt_dataset, self.dt_dataset, self._nonempty_iou_pairs = prepared["copies"]
                    return
                super()._prepare()
                if prepared is not None:
                    prepared.update(key=(self.params.imgIds, self.params.catIds),
                                    copies=(self.gt_dataset, self.dt_dataset, self._nonempty_iou_pairs))

        kw = {"kpt_oks_sigmas": sigmas} if sigmas is not None else {}
        # one thread for the mask IoUs: each (image, category)'s call is mostly Python, and a pool
        # of threads made the segm evaluation slower, not faster (2.3-2.8 s against 1.6-1.9 s on
        # 1,000 images, docs/BENCHMARKS.md)
        return Faster(coco_gt, coco_dt, iou_type, print_function=lambda *a, **k: None,
                      rle_iou_max_workers=1, **kw)

    class Reference(mixin, COCOeval):
        def _gt_dt(self, imgId, catId):  # noqa: N803
            return self._gts[imgId, catId], self._dts[imgId, catId]

    E = Reference(coco_gt, coco_dt, iou_type)
    if sigmas is not None:
        E.params.kpt_oks_sigmas = np.asarray(sigmas)
    return E


class _MaskIous:
    """segm: each (image, category)'s mask IoUs by pycocotools' own function from the masks'
    compressed strings, as pycocotools' COCOeval computes them, with either backend; so that
    faster-coco-eval need not convert every mask to its own RLE first (params.compute_rle off):
    that conversion took 0.6 s of the evaluation's 1.6 on 1,000 images, more than the IoUs.
    When `kept` is a dict, each is kept there with the ids of its rows (the detections in the
    order computeIoU sorts them) and columns (the ground truth): the matching of the manifold
    figures takes the same IoUs instead of computing them again."""

    kept: dict | None = None

    def computeIoU(self, imgId, catId):  # noqa: N802, N803  (COCOeval's names)
        gts, dts = self._gt_dt(imgId, catId)
        if len(gts) == 0 or len(dts) == 0:
            return []
        inds = np.argsort([-d["score"] for d in dts], kind="mergesort")[: self.params.maxDets[-1]]
        dts = [dts[i] for i in inds]
        ious = mask_utils.iou([d["segmentation"] for d in dts], [g["segmentation"] for g in gts],
                              [int(g.get("iscrowd", 0)) for g in gts])
        if self.kept is not None:
            self.kept[imgId, catId] = ([g["id"] for g in gts], [d["id"] for d in dts], np.asarray(ious))
        return ious


def _evaluator(backend: str, coco_gt, coco_dt, iou_type: str, sigmas, perms, keep: dict | None,
               prepared: dict | None):
    mixin = _SymmetricOks if perms is not None else _MaskIous if iou_type == "segm" else _Plain
    E = with_similarity(mixin, backend, coco_gt, coco_dt, iou_type, sigmas, prepared)
    if perms is not None:
        E.perms_of_gt = perms
    if iou_type == "segm":
        E.kept = keep
        E.params.compute_rle = False  # faster-coco-eval's switch (pycocotools has none)
    only_what_ap_reads(E.params)
    return E


def only_what_ap_reads(p) -> None:
    """COCOeval parameters cut to what AP@[.5:.95] reads: the area range "all" and the last
    maxDets. The small/medium/large ranges and the other maxDets would be matched and
    accumulated too (4 x 3 times for boxes and masks) and never read: the C++ evaluation took
    1.3 s on 1,000 images, most of it for them. The figures for "all" are the same to the bit."""
    p.areaRng, p.areaRngLbl = [p.areaRng[p.areaRngLbl.index("all")]], ["all"]
    p.maxDets = [p.maxDets[-1]]


@dataclass
class Inputs:
    """What COCOeval reads for one task: the ground truth (a copy, class-agnostic or not) and the
    detections as COCO objects. The keypoint evaluations (AP_kp, AP_kp_sym) share
    one: COCOeval marks the same flags on it each time, and building it costs as much as an
    evaluation's matching."""

    dataset: dict
    coco_gt: object
    coco_dt: object
    prepared: dict = field(default_factory=dict)  # with_similarity's, shared by its evaluations


def inputs(gt: GroundTruth, records: list[dict], iou_type: str, class_agnostic: bool,
           backend: str | None = None) -> Inputs | None:
    """The COCO objects for `iou_type` (None when no record carries what it needs)."""
    backend = backend_name(backend)
    field = {"bbox": "bbox", "segm": "segmentation", "keypoints": "keypoints"}[iou_type]
    mine = [r for r in records if field in r]
    if not mine:
        return None
    dataset = gt_dataset(gt, class_agnostic)
    with contextlib.redirect_stdout(io.StringIO()):
        coco_gt = _coco(dataset, backend)
        coco_dt = _load_results(coco_gt, mine, iou_type, backend, class_agnostic)
    return Inputs(dataset, coco_gt, coco_dt)


def evaluate(gt: GroundTruth, records: list[dict], iou_type: str, class_agnostic: bool,
             symmetric: bool = False, backend: str | None = None,
             given: Inputs | None = None, keep_ious: dict | None = None) -> tuple[float | None, dict]:
    """AP@[.5:.95] in percent (None when no record carries what `iou_type` needs) and the AP
    of each category (by ground-truth category id; {} when class-agnostic). `given`: the
    inputs(...) of these records, made already. `keep_ious` (segm): filled with
    (image, category) -> (ground-truth ids, detection ids, IoUs [D, G]) as COCOeval computed them,
    the detections numbered from 1 in the order of the records that have the task's field."""
    backend = backend_name(backend)
    made = given or inputs(gt, records, iou_type, class_agnostic, backend)
    if made is None:
        return None, {}
    perms = None
    if symmetric:
        perms = {a["id"]: gt.permutations(a.get("_type", a["category_id"]))
                 for a in made.dataset["annotations"]}
    sigmas = np.full(gt.num_keypoints, gt.oks_sigma) if iou_type == "keypoints" else None
    with contextlib.redirect_stdout(io.StringIO()):
        E = _evaluator(backend, made.coco_gt, made.coco_dt, iou_type, sigmas, perms,
                       keep_ious, made.prepared)
        E.evaluate()
        E.accumulate()
    # [T, R, K]: area "all", the last maxDets (100 detections for boxes and masks, 20 for
    # keypoints): what summarize() averages for stats[0]
    prec = np.asarray(E.eval["precision"])[:, :, :, 0, -1]
    per_cat = {}
    if not class_agnostic:
        for k, cid in enumerate(E.params.catIds):
            pk = prec[:, :, k]
            per_cat[int(cid)] = float(np.mean(pk[pk > -1]) * 100) if (pk > -1).any() else None
    return max(0.0, float(np.mean(prec[prec > -1])) * 100 if (prec > -1).any() else 0.0), per_cat
