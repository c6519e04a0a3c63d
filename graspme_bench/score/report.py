"""The score report: every metric, per category, with provenance (docs/METRICS.md)."""

from __future__ import annotations

import numpy as np
from pycocotools import mask as mask_utils

from graspme_bench.score import coco, manifold
from graspme_bench.score.groundtruth import GroundTruth
from graspme_bench.score.manifold_ap import manifold_ap_from_pairs, pair_ious
from graspme_bench.score.validate import Predictions

# 1.1: mDist_paper; 1.2: the manifold region exact (no drawing library), AP_manifold, the
# figures at an operating point, boxes copied from the ground truth shown as such; 1.3:
# AP_manifold with each detection's object decided once (adding detections cannot raise it),
# ranked class-agnostic and reported both ways, IoU_full never drawn through absent keypoints,
# equal scores ordered by content, not by the file; 1.4: each record's object decided by that
# record and the ground truth alone (an object's candidate its best-scored record), one matching
# for every figure, keypoints beyond the image's bound refused, equal scores and the cap never read
# the category
METRIC_VERSION = "1.4"
# The mode every leaderboard table ranks by (docs/METRICS.md, "One mode per table"): the paper's
# M configs are class-agnostic, the Unseen split's types are by design unknown to a model, and
# copies of a detection in other categories can raise a per-class AP, never a class-agnostic one.
RANKED_MODE = "class_agnostic"
METRIC_KEYS = ("AP_manifold", "AP_bb", "AP_segm", "AP_kp", "AP_kp_sym", "IoU_clip", "IoU_clip_std",
               "IoU_full", "IoU_full_std", "mDist", "mDist_std", "mDist_sym", "mDist_paper", "matched")
MANIFOLD_KEYS = ("matched", "IoU_clip", "IoU_full", "mDist", "mDist_sym", "mDist_paper")
SCORE_MIN = 0.5  # the default operating point


def boxes_from_ground_truth(gt: GroundTruth, records: list[dict]) -> bool:
    """Are the predictions boxes copied from the ground truth (every record a bbox equal to one
    of its image's true boxes, no masks): the Random baseline's setting. Their AP_bb says
    nothing about a method."""
    if not records or any("segmentation" in r or "bbox" not in r for r in records):
        return False
    true: dict[int, set] = {}
    for a in gt.coco["annotations"]:
        true.setdefault(a["image_id"], set()).add(tuple(float(v) for v in a["bbox"]))
    return all(tuple(float(v) for v in r["bbox"]) in true.get(r["image_id"], ()) for r in records)


def _with_boxes(records: list[dict]) -> list[dict]:
    """Box AP scores a record's bbox, or the box of its mask when it has none."""
    out = []
    for r in records:
        if "bbox" not in r and "segmentation" in r:
            r = {**r, "bbox": [float(x) for x in mask_utils.toBbox(r["segmentation"])]}
        out.append(r)
    return out


def _manifold_summary(values: list[dict]) -> dict:
    if not values:
        return dict.fromkeys(("IoU_clip", "IoU_clip_std", "IoU_full", "IoU_full_std", "mDist",
                              "mDist_std", "mDist_sym"))
    a = {k: np.array([v[k] for v in values]) for k in values[0]}
    return {"IoU_clip": 100 * a["iou_clip"].mean(), "IoU_clip_std": 100 * a["iou_clip"].std(),
            "IoU_full": 100 * a["iou_full"].mean(), "IoU_full_std": 100 * a["iou_full"].std(),
            "mDist": a["dist"].mean(), "mDist_std": a["dist"].std(), "mDist_sym": a["dist_sym"].mean()}


def _ap_manifold_both_ways(gt: GroundTruth, records: list[dict], pairs: list, ious: dict,
                           mask_ious: dict, class_agnostic: bool, regions: dict) -> dict[bool, tuple]:
    """AP_manifold (and per category) class-agnostic (True) and per class (False). `pairs`: the
    matching of every record in the mode asked for (the one matching of every figure), `ious`
    its pairs' manifold IoUs (more are added for the other mode's pairs); `mask_ious` the segm
    evaluation's IoUs in that mode, which serve the other mode's matching too."""
    if not records:
        return {True: (0.0, {}), False: (0.0, {})}
    dets = [r for r in records if "keypoints" in r]
    if not dets:
        return {True: (None, {}), False: (None, {})}
    out = {}
    for mode in (class_agnostic, not class_agnostic):
        mine = pairs if mode == class_agnostic else manifold.match(
            gt, records, mode, mask_ious or None, ious_class_agnostic=class_agnostic)
        out[mode] = manifold_ap_from_pairs(gt, dets, mine, pair_ious(gt, mine, ious, regions), mode)
    return out


def score(gt: GroundTruth, preds: Predictions, class_agnostic: bool = False,
          score_min: float = SCORE_MIN) -> dict:
    """The report. The manifold figures (matched, IoU, mDist) are means over the matched pairs
    of every detection, as the paper's; `operating_point` gives them again for the detections
    scoring at least `score_min`, so that low-score detections cannot inflate them unseen."""
    records = preds.records
    notes = []
    has = {f: any(f in r for r in records) for f in ("bbox", "segmentation", "keypoints")}
    m: dict = {}
    mask_ious: dict = {}  # the segm evaluation's, for the matching
    if not records:
        notes.append("no predictions: every AP is 0")
        m.update(AP_bb=0.0, AP_segm=0.0, AP_kp=0.0, AP_kp_sym=0.0)
        per_ap: dict[str, dict] = {}
        kp_inputs = None
    else:
        m["AP_bb"], ap_bb = coco.evaluate(gt, _with_boxes(records), "bbox", class_agnostic)
        m["AP_segm"], ap_segm = coco.evaluate(gt, records, "segm", class_agnostic, keep_ious=mask_ious)
        kp_inputs = coco.inputs(gt, records, "keypoints", class_agnostic)
        m["AP_kp"], ap_kp = coco.evaluate(gt, records, "keypoints", class_agnostic, given=kp_inputs)
        m["AP_kp_sym"], ap_kps = coco.evaluate(gt, records, "keypoints", class_agnostic, symmetric=True,
                                               given=kp_inputs)
        per_ap = {"AP_bb": ap_bb, "AP_segm": ap_segm, "AP_kp": ap_kp, "AP_kp_sym": ap_kps}
        if not has["bbox"] and not has["segmentation"]:
            notes.append("AP_bb is null: no prediction has a bbox or a mask")
        if not has["segmentation"]:
            notes.append("AP_segm is null: no prediction has a segmentation mask")
        if not has["keypoints"]:
            notes.append("AP_manifold, AP_kp, AP_kp_sym, IoU and mDist are null: no prediction has keypoints")

    # one matching for every figure: matched, IoU, mDist and AP_manifold (manifold.match)
    pairs = manifold.match(gt, records, class_agnostic, mask_ious if has["segmentation"] else None)
    regions: dict = {}  # the ground truth's manifold regions, made once for both modes
    metrics = manifold.pairs_metrics(gt, pairs, regions)
    ious = {(p.pred["_index"], p.gt["id"]): v["iou_clip"]
            for p, v in zip(pairs, metrics, strict=True) if v is not None}
    modes = _ap_manifold_both_ways(gt, records, pairs, ious, mask_ious, class_agnostic, regions)
    m["AP_manifold"], per_ap["AP_manifold"] = modes[class_agnostic]
    gt_boxes = boxes_from_ground_truth(gt, records)
    if gt_boxes:
        m["AP_bb"] = None
        per_ap["AP_bb"] = {}
        notes.append("the boxes are the ground truth's (no masks): AP_bb is not the method's and is "
                     "left out (-); the keypoint and manifold figures are those of keypoints in true boxes")
    values = [(p.category_id, v) for p, v in zip(pairs, metrics, strict=True) if v is not None]
    terms = manifold.closest_set_distances(gt, records)
    nearest = [t for t in terms if t is not None]
    m.update(_manifold_summary([v for _, v in values]))
    n_gt = len(gt.coco["annotations"])
    m["matched"] = 100.0 * len(pairs) / n_gt if n_gt else None
    m["mDist_paper"] = float(np.mean([d for _, d in nearest])) if nearest else None
    # The operating point. The matching takes detections in order of score, so the pairs of the
    # detections scoring >= score_min are those it formed first: the same pairs, no rematch.
    kept = [r for r in records if r["score"] >= score_min]
    op_pairs = [(p, v) for p, v in zip(pairs, metrics, strict=True) if p.pred["score"] >= score_min]
    op_nearest = [t for r, t in zip(records, terms, strict=True) if t is not None and r["score"] >= score_min]
    op = _manifold_summary([v for _, v in op_pairs if v is not None])
    op["matched"] = 100.0 * len(op_pairs) / n_gt if n_gt else None
    op["mDist_paper"] = float(np.mean([d for _, d in op_nearest])) if op_nearest else None

    per_category = {}
    for cid, cat in gt.categories.items():
        vals = [v for c, v in values if c == cid]
        n_c = sum(1 for a in gt.coco["annotations"] if a["category_id"] == cid)
        entry = {k: per_ap.get(k, {}).get(cid)
                 for k in ("AP_manifold", "AP_bb", "AP_segm", "AP_kp", "AP_kp_sym")}
        entry.update(_manifold_summary(vals))
        near_c = [d for c, d in nearest if c == cid]
        entry["mDist_paper"] = float(np.mean(near_c)) if near_c else None
        entry["matched"] = 100.0 * sum(1 for p in pairs if p.category_id == cid) / n_c if n_c else None
        entry["objects"] = n_c
        per_category[cat["name"]] = _round(entry)
    return {
        "metric_version": METRIC_VERSION, "oks_sigma": gt.oks_sigma, "class_agnostic": class_agnostic,
        "metrics": _round({k: m.get(k) for k in METRIC_KEYS}),
        "ranking": _round({"AP_manifold_class_agnostic": modes[True][0],
                           "AP_manifold_per_class": modes[False][0]}) | {"mode": RANKED_MODE},
        "operating_point": {"score_min": score_min, "detections": len(kept),
                            "metrics": _round({k: op.get(k) for k in MANIFOLD_KEYS})},
        "boxes": "ground_truth" if gt_boxes else "predicted",
        "per_category": per_category,
        "dataset": {"split": gt.split, "subset": gt.subset, "annotations_sha256": gt.digest,
                    "split_spec_sha256": gt.coco.get("info", {}).get("split_spec_sha256"),
                    "seed": gt.coco.get("info", {}).get("seed"),
                    "images": len(gt.coco["images"]), "objects": n_gt},
        "predictions": {"sha256": preds.sha256, "records": len(records),
                        "with_keypoints": sum("keypoints" in r for r in records),
                        "matched_pairs": len(pairs)},
        "notes": notes, "warnings": preds.warnings + _nothing_matched(records, pairs, gt),
    }


def _nothing_matched(records: list, pairs: list, gt) -> list[str]:
    """A warning when no detection matches any object: the file is most likely of other images
    whose ids and categories happen to fit (every split numbers its test scenes alike)."""
    if not records or pairs:
        return []
    return [f"none of the {len(records):,} detections matches an object of {gt.split}/{gt.subset} "
            f"(mask, box or OKS overlap >= 0.5): predictions made on another split or subset? Image ids "
            f"are alike in every split (test scene i is image 2,000,000 + i)"]


def _round(d: dict) -> dict:
    return {k: (None if v is None else round(float(v), 4)) if k != "objects" else v for k, v in d.items()}


def table(report: dict, per_category: bool = False) -> str:
    """A readable summary of a report: the ranked figure first (AP_manifold class-agnostic,
    as the leaderboard ranks), then the per-class one, then the other figures under the name of
    the mode they were scored in."""
    m = report["metrics"]
    f = lambda v, d=1: "-" if v is None else f"{v:.{d}f}"  # noqa: E731
    ds = report["dataset"]
    gt_boxes = report.get("boxes") == "ground_truth"
    mode = "class-agnostic" if report["class_agnostic"] else "per class"
    lines = [f"{ds['split']}/{ds['subset']}: {ds['images']} images, {ds['objects']} objects; "
             f"{report['predictions']['records']} predictions"
             f"{'; boxes: the ground truth' + chr(39) + 's' if gt_boxes else ''}"]
    rk = report.get("ranking")
    if rk:
        lines += [f"  AP_manifold, class-agnostic: {f(rk['AP_manifold_class_agnostic']):>5}   "
                  f"(the headline: the leaderboard ranks by it)",
                  f"  AP_manifold, per class:      {f(rk['AP_manifold_per_class']):>5}"]
    flag = " (--class-agnostic)" if report["class_agnostic"] else " (without --class-agnostic)"
    lines += [f"  {mode}{flag}:",
              "    AP_bb  AP_segm  AP_kp  AP_kp_sym  IoU_clip        IoU_full        mDist"
              "         mDist_sym  mDist_paper  matched",
              f"    {f(m['AP_bb']):>5}  {f(m['AP_segm']):>7}  {f(m['AP_kp']):>5}  "
              f"{f(m['AP_kp_sym']):>9}  "
              f"{f(m['IoU_clip']):>5} +- {f(m['IoU_clip_std']):<5}  {f(m['IoU_full']):>5} +- "
              f"{f(m['IoU_full_std']):<5}  {f(m['mDist']):>5} +- {f(m['mDist_std']):<5} "
              f"{f(m['mDist_sym']):>9}  {f(m['mDist_paper']):>11}  {f(m['matched']):>6}"]
    op = report.get("operating_point")
    if op:
        o = op["metrics"]
        lines.append(f"  at score >= {op['score_min']:g} ({op['detections']} detections): "
                     f"IoU_clip {f(o['IoU_clip'])}  IoU_full {f(o['IoU_full'])}  mDist {f(o['mDist'])}  "
                     f"mDist_sym {f(o['mDist_sym'])}  mDist_paper {f(o['mDist_paper'])}  "
                     f"matched {f(o['matched'])}")
    if per_category:
        lines += [f"  per category ({mode}):",
                  "    category           AP_manifold  AP_bb  AP_segm  AP_kp  AP_kp_sym  IoU_clip  mDist"
                  "  matched"]
        for name, c in report["per_category"].items():
            lines.append(f"    {name:<18} {f(c.get('AP_manifold')):>11}  {f(c['AP_bb']):>5}  "
                         f"{f(c['AP_segm']):>7}  {f(c['AP_kp']):>5}  "
                         f"{f(c['AP_kp_sym']):>9}  {f(c['IoU_clip']):>8}  {f(c['mDist']):>5}  "
                         f"{f(c['matched']):>7}")
    for n in report["notes"] + report["warnings"]:
        lines.append(f"  note: {n}")
    return "\n".join(lines)
