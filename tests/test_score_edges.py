"""The scorer where bugs hide that a perfect or a random file never shows (issue 45): padding
keypoints (types with k < K real ones, padded to K with v = 0), the matching's fast paths
against its slow one, values exactly at a threshold, the last scene of a range, standard
deviations of the right series. Each answer comes from outside the code under test:
pycocotools' own OKS, COCO's definition of a match (IoU >= 0.5), numpy on the pairs."""

import contextlib
import copy
import io
import json

import numpy as np
import pytest
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from graspme_bench.score import manifold
from graspme_bench.score.groundtruth import load_ground_truth
from graspme_bench.score.manifold_ap import manifold_ap_from_pairs


def _padded(gt_coco: dict) -> list[dict]:
    """The annotations of types with fewer real keypoints than K, with at least one visible."""
    out = []
    for a in gt_coco["annotations"]:
        v = np.asarray(a["keypoints"]).reshape(-1, 3)[:, 2]
        if (v == 0).any() and (v > 0).any():
            out.append(a)
    return out


def test_oks_equals_pycocotools_and_ignores_the_padding(part_ds):
    """Keypoints-only matching uses OKS: pycocotools' computeOks on the same records (its padding
    v = 0 is not a keypoint), whatever a prediction writes in the padding slots."""
    gt = load_ground_truth(part_ds)
    rng = np.random.default_rng(3)
    anns = _padded(gt.coco)
    assert len(anns) >= 5, "the fixture has padded types"
    image = anns[0]["image_id"]
    gts = [a for a in gt.coco["annotations"] if a["image_id"] == image]
    preds = []
    for n, a in enumerate(gts):
        kp = np.asarray(a["keypoints"], float).reshape(-1, 3)
        kp[:, :2] += rng.normal(0, 1.5, (len(kp), 2))
        kp[kp[:, 2] == 0, :2] = rng.uniform(-500, 500, (int((kp[:, 2] == 0).sum()), 2))  # padding: anywhere
        kp[:, 2] = 1
        preds.append({"image_id": image, "category_id": a["category_id"], "score": 0.9 - 0.01 * n,
                      "keypoints": kp.reshape(-1).tolist()})
    with contextlib.redirect_stdout(io.StringIO()):
        c = COCO()
        c.dataset = copy.deepcopy(gt.coco)
        c.createIndex()
        E = COCOeval(c, c.loadRes(copy.deepcopy(preds)), "keypoints")
        E.params.kpt_oks_sigmas = np.full(gt.num_keypoints, 0.05)
        E.params.imgIds = [image]
        E._prepare()
        checked = 0
        for cat in E.params.catIds:
            ref = np.asarray(E.computeOks(image, cat))  # [its detections by score, its objects]
            if ref.size == 0:
                continue
            cols = E._gts[image, cat]
            rows = sorted((p for p in preds if p["category_id"] == cat), key=lambda p: -p["score"])
            seen = [j for j, g in enumerate(cols) if any(v > 0 for v in g["keypoints"][2::3])]
            for row, p in enumerate(rows):
                mine = manifold._oks(np.asarray(p["keypoints"]).reshape(-1, 3), cols, 0.05)
                # (an object with no visible keypoint: COCO measures from its box; never matched by it here)
                assert np.allclose(mine[seen], ref[row][seen], atol=1e-9), (cat, row, mine, ref[row])
                checked += len(seen)
    assert checked >= 3


def _box_record(image_id, category_id, bbox, score=0.9, n=0):
    return {"image_id": image_id, "category_id": category_id, "score": score, "bbox": bbox, "_index": n}


def test_a_box_iou_of_exactly_one_half_is_a_match(part_ds):
    """COCO counts IoU >= 0.5 a match (COCOeval.evaluateImg skips only IoU < t): a box of half the
    truth's height, at its top edge, has IoU exactly 0.5 and must match; one a hair smaller not."""
    gt = load_ground_truth(part_ds)
    a = max(gt.coco["annotations"], key=lambda a: a["bbox"][2] * a["bbox"][3])
    x, y, w, h = a["bbox"]
    half = [x, y, w, h / 2]
    assert manifold.box_iou(np.array([half]), np.array([a["bbox"]]))[0, 0] == 0.5
    pairs = manifold.match(gt, [_box_record(a["image_id"], a["category_id"], half)], class_agnostic=False)
    assert [p.gt["id"] for p in pairs] == [a["id"]]
    less = [x, y, w, h / 2 * (1 - 1e-6)]
    rec = _box_record(a["image_id"], a["category_id"], less)
    assert manifold.match(gt, [rec], class_agnostic=False) == []


def test_box_iou_against_the_area_of_overlap_by_hand():
    """Boxes xywh; the overlap counted on a fine grid of the plane (so that width and height,
    left and bottom edges, each matter)."""
    rng = np.random.default_rng(0)
    a = np.column_stack([rng.uniform(0, 20, 40), rng.uniform(0, 20, 40), rng.uniform(1, 15, 40),
                         rng.uniform(1, 15, 40)])
    b = np.column_stack([rng.uniform(0, 20, 40), rng.uniform(0, 20, 40), rng.uniform(1, 15, 40),
                         rng.uniform(1, 15, 40)])
    got = manifold.box_iou(a, b)
    for i in range(40):
        (ax, ay, aw, ah), (bx, by, bw, bh) = a[i], b[i]
        iw = max(0.0, min(ax + aw, bx + bw) - max(ax, bx))
        ih = max(0.0, min(ay + ah, by + bh) - max(ay, by))
        assert got[i, i] == pytest.approx(iw * ih / (aw * ah + bw * bh - iw * ih))
    tall = np.array([[0.0, 0.0, 2.0, 10.0]])
    assert manifold.box_iou(tall, np.array([[0.0, 8.0, 2.0, 10.0]]))[0, 0] == pytest.approx(4 / 36)


def test_an_iou_exactly_at_a_threshold_is_a_true_positive_there(part_ds):
    """AP_manifold reads the thresholds as COCO does (IoU >= t): one object, one detection of IoU
    exactly 0.5 is a true positive at 0.5 only: AP 1/10 of the thresholds."""
    gt = load_ground_truth(part_ds)
    a = next(a for a in gt.coco["annotations"] if any(v > 0 for v in a["keypoints"][2::3]))
    one = copy.copy(gt)
    one.coco = {**gt.coco, "annotations": [a]}
    rec = {"image_id": a["image_id"], "category_id": a["category_id"], "score": 0.9, "_index": 0,
           "keypoints": a["keypoints"]}
    pair = manifold.Pair(a, rec, a["category_id"])
    from pycocotools.cocoeval import Params

    thr = Params(iouType="keypoints").iouThrs  # COCO's own thresholds, as floats
    for iou, want in ((thr[0], 10.0), (thr[5], 60.0), (thr[9], 100.0), (np.nextafter(thr[0], 0), 0.0)):
        ap, _ = manifold_ap_from_pairs(one, [rec], [pair], {(0, a["id"]): iou}, class_agnostic=True)
        assert ap == pytest.approx(want), (iou, ap)


def test_grasp_targets_take_each_objects_k_predicted_keypoints(part_ds):
    """grasp-eval tries the predicted manifold through the object's k real keypoints: the first k
    of the prediction, never its padding (here put far off, where a grasp would fail)."""
    from graspme_bench.baselines import registry
    from graspme_bench.baselines.oracle import plugin as oracle
    from graspme_bench.grasp.evaluate import targets
    from graspme_bench.score.validate import validate_records

    gt = load_ground_truth(part_ds)
    raw = registry.run(oracle, part_ds)
    for r in raw:
        kp = np.asarray(r["keypoints"], float).reshape(-1, 3)
        kp[kp[:, 2] == 0, :2] = -120.0  # off the 128 px image, inside the bound
        r["keypoints"] = kp.reshape(-1).tolist()
    records, _ = validate_records(raw, gt.images, set(gt.categories), gt.num_keypoints)
    by_image, _ = targets(gt, records, seed=0, class_agnostic=True)
    ann = {a["id"]: a for a in gt.coco["annotations"]}
    padded = 0
    for tlist in by_image.values():
        for t in tlist:
            kg = np.asarray(ann[t.annotation_id]["keypoints"], float).reshape(-1, 3)
            k = int((kg[:, 2] > 0).sum())
            assert t.matched and len(t.points["predictions"]) == k == len(t.points["ground_truth"])
            assert np.allclose(t.points["predictions"], kg[:k, :2], atol=1e-3)
            padded += k < len(kg)
    assert padded >= 5


def _without_keypoints(tmp_path, part_ds):
    """A copy of the fixture in which one object has no keypoints (all v = 0, as COCO's people
    with num_keypoints 0): COCO ignores such an object in keypoint AP, found or not."""
    import shutil

    root = tmp_path / "gt"
    shutil.copytree(part_ds.parent, root)
    ds = root / part_ds.name
    coco = json.loads((ds / "annotations.json").read_text())
    a = coco["annotations"][3]
    a["keypoints"] = [0 if n % 3 == 2 else v for n, v in enumerate(a["keypoints"])]
    a["num_keypoints"] = 0
    (ds / "annotations.json").write_text(json.dumps(coco))
    return ds, a["id"]


@pytest.mark.parametrize("found", [True, False])
def test_an_object_without_keypoints_is_ignored_by_ap_manifold_as_coco_ignores_it(tmp_path, part_ds, found):
    from graspme_bench.baselines import registry
    from graspme_bench.baselines.oracle import plugin as oracle
    from graspme_bench.score.api import score_file

    ds, hidden = _without_keypoints(tmp_path, part_ds)
    preds = registry.run(oracle, ds)
    coco = json.loads((ds / "annotations.json").read_text())
    box = next(a["bbox"] for a in coco["annotations"] if a["id"] == hidden)
    if not found:
        preds = [p for p in preds if p["bbox"] != box]
    p = tmp_path / "preds.json"
    p.write_text(json.dumps(preds))
    r = score_file(p, data=ds, log=lambda m: None)
    assert r["metrics"]["AP_kp"] == pytest.approx(100.0)  # pycocotools: the object is ignored
    assert r["metrics"]["AP_manifold"] == pytest.approx(100.0)
    assert r["ranking"]["AP_manifold_class_agnostic"] == pytest.approx(100.0)


def test_a_subset_without_its_dataset_file_is_scored_with_the_benchmarks_sigma(tmp_path, part_ds):
    """A subset folder copied on its own (no dataset.json beside it) is scored with sigma 0.05
    all the same: the same AP_kp as with the file, which is pycocotools' at sigma 0.05."""
    import shutil

    from graspme_bench.score.api import score_file
    from tests.test_score import _noisy
    from tests.test_score_imperfect import _cocoeval

    alone = tmp_path / "alone" / "test"
    shutil.copytree(part_ds, alone)
    assert not (alone.parent / "dataset.json").exists() and (part_ds.parent / "dataset.json").exists()
    preds = _noisy(part_ds, seed=2)
    p = tmp_path / "preds.json"
    p.write_text(json.dumps(preds))
    with_file = score_file(p, data=part_ds, log=lambda m: None)
    without = score_file(p, data=alone, log=lambda m: None)
    assert without["oks_sigma"] == with_file["oks_sigma"] == 0.05
    gt = json.loads((part_ds / "annotations.json").read_text())
    ref = _cocoeval(gt, preds, "keypoints", len(preds[0]["keypoints"]) // 3)
    assert 3 < ref < 95  # reports keep 4 decimals
    assert without["metrics"]["AP_kp"] == pytest.approx(ref, abs=1e-4) and \
        without["metrics"]["AP_kp"] == with_file["metrics"]["AP_kp"]


def _perms(symmetry: str, k: int) -> list[list[int]]:
    """The orders of a type's k keypoints that draw the same manifold, written out by hand."""
    ident = list(range(k))
    if symmetry == "reversible":
        return [ident, ident[::-1]]
    if symmetry == "cyclic":
        return [ident[s:] + ident[:s] for s in range(k)] + [(ident[s:] + ident[:s])[::-1] for s in range(k)]
    return [ident]


def test_each_mean_and_spread_is_of_its_own_series(tmp_path, part_ds):
    """mDist, mDist_sym, IoU_clip, IoU_full and their standard deviations, from pairs matched
    independently (metric 1.4's assignment on decoded masks) and measured here: some predictions flag
    their last keypoint absent (IoU_full differs from IoU_clip), some list theirs backwards
    (mDist_sym differs from mDist)."""
    from graspme_bench.score.api import score_file
    from graspme_bench.score.validate import validate_records
    from tests.test_score import _noisy
    from tests.test_score_imperfect import _mask_candidate_pairs

    preds = _noisy(part_ds, seed=4)
    for n, p in enumerate(preds):
        kp = np.asarray(p["keypoints"], float).reshape(-1, 3)
        k = int((kp[:, 2] > 0).sum())
        if n % 3 == 0 and k >= 3:
            kp[k - 1, 2] = 0
        if n % 4 == 1:
            kp[:k, :2] = kp[:k, :2][::-1]
        p["keypoints"] = kp.reshape(-1).tolist()
    preds = json.loads(json.dumps(preds))
    path = tmp_path / "preds.json"
    path.write_text(json.dumps(preds))
    m = score_file(path, data=part_ds, log=lambda m: None)["metrics"]
    gt = load_ground_truth(part_ds)
    recs, _ = validate_records(preds, gt.images, set(gt.categories), gt.num_keypoints)
    ann = {a["id"]: a for a in gt.coco["annotations"]}
    d, ds, clip, full = [], [], [], []
    for i, gid in _mask_candidate_pairs(gt.coco["annotations"], recs, class_agnostic=False):
        a, kp = ann[gid], np.asarray(recs[i]["keypoints"], float).reshape(-1, 3)
        g = np.asarray(a["keypoints"], float).reshape(-1, 3)
        k = int((g[:, 2] > 0).sum())
        cat = gt.categories[a["category_id"]]
        d.append(np.linalg.norm(kp[:k, :2] - g[:k, :2], axis=1).mean())
        ds.append(min(np.linalg.norm(kp[perm, :2] - g[:k, :2], axis=1).mean()
                      for perm in _perms(cat.get("symmetry", "none"), k)))
        im = gt.images[a["image_id"]]
        limit = float(max(im["width"], im["height"]))
        args = (cat.get("manifold", "line"), manifold.line_width(a["bbox"]), limit)
        clip.append(manifold.manifold_iou(g[:k, :2], kp[:k, :2], *args))
        flagged = kp[kp[:, 2] != 0, :2]
        full.append(manifold.manifold_iou(g[:k, :2], flagged, *args) if len(flagged) >= 2 else 0.0)
    assert len(d) > 20 and np.std(d) > 0.5 and abs(np.std(clip) - np.std(full)) > 0.005
    assert np.mean(ds) < np.mean(d) - 0.2 and abs(np.std(ds) - np.std(d)) > 0.1
    for key, series, scale in (("mDist", d, 1), ("mDist_sym", ds, 1), ("IoU_clip", clip, 100),
                               ("IoU_full", full, 100)):
        assert m[key] == pytest.approx(scale * np.mean(series), abs=2e-4), key
        if f"{key}_std" in m:
            assert m[f"{key}_std"] == pytest.approx(scale * np.std(series), abs=2e-4), key
