"""The scorer on imperfect predictions, each answer derived independently of the scorer's code:
pycocotools run by the book (per category too), a brute-force best keypoint order, constructed
matching cases and distances computed by hand. The oracle (every metric 100 or 0) cannot tell a
mean from a max, or a threshold of 0.5 from 0.1; these can."""

import contextlib
import copy
import io
import json
import shutil

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from graspme_bench.baselines.oracle import plugin as oracle
from graspme_bench.score.api import score_file
from graspme_bench.score.manifold import line_width, manifold_iou
from tests.test_score import _noisy


def _score(tmp_path, preds, ds, **kw):
    p = tmp_path / "preds.json"
    p.write_text(json.dumps(preds))
    return score_file(p, data=ds, log=lambda m: None, **kw)


def _cocoeval(gt: dict, preds: list[dict], iou_type: str, k: int, cat_ids=None) -> float:
    """pycocotools' COCOeval by the book, on plain dicts; AP in percent (-100 for no data)."""
    keep = {"bbox": "bbox", "segm": "segmentation", "keypoints": "keypoints"}[iou_type]
    dts = [{"image_id": p["image_id"], "category_id": p["category_id"], "score": p["score"],
            keep: p[keep]} for p in preds]
    with contextlib.redirect_stdout(io.StringIO()):
        c = COCO()
        c.dataset = copy.deepcopy(gt)
        c.createIndex()
        E = COCOeval(c, c.loadRes(dts), iou_type)
        if iou_type == "keypoints":
            E.params.kpt_oks_sigmas = np.full(k, 0.05)
        if cat_ids is not None:
            E.params.catIds = cat_ids
        E.evaluate()
        E.accumulate()
        E.summarize()
    return E.stats[0] * 100


@pytest.mark.parametrize("which, k", [("part_ds", 10), ("simple_ds", 2)])
def test_per_category_ap_equals_pycocotools_per_category(tmp_path, request, which, k):
    ds = request.getfixturevalue(which)
    gt = json.loads((ds / "annotations.json").read_text())
    preds = _noisy(ds, seed=5)
    r = _score(tmp_path, preds, ds)
    checked = 0
    for cat in gt["categories"]:
        if not any(a["category_id"] == cat["id"] for a in gt["annotations"]):
            continue
        for key, t in (("AP_bb", "bbox"), ("AP_segm", "segm"), ("AP_kp", "keypoints")):
            ref = _cocoeval(gt, preds, t, k, cat_ids=[cat["id"]])
            assert r["per_category"][cat["name"]][key] == pytest.approx(ref, abs=1e-3), (cat["name"], key)
            checked += 0 < ref < 100
    assert checked >= 3  # imperfect per-category values, not only 0 and 100


def _without_symmetry(ds, tmp_path):
    """A copy of the subset whose categories declare no symmetry."""
    root = tmp_path / "nosym"
    (root / ds.name).mkdir(parents=True)
    shutil.copy(ds.parent / "dataset.json", root / "dataset.json")
    gt = json.loads((ds / "annotations.json").read_text())
    for c in gt["categories"]:
        c["symmetry"] = "none"
    (root / ds.name / "annotations.json").write_text(json.dumps(gt))
    return root / ds.name


def _oks(pred: np.ndarray, g: dict, sigma=0.05) -> float:
    """COCO's OKS of keypoints pred [K, 2] with one ground truth, written out afresh."""
    kg = np.asarray(g["keypoints"], float).reshape(-1, 3)
    vis = kg[:, 2] > 0
    d2 = ((pred - kg[:, :2]) ** 2).sum(axis=1)
    return float(np.exp(-d2 / (2 * sigma) ** 2 / (g["area"] + np.spacing(1)) / 2)[vis].mean())


def _orders(symmetry, k, K):
    ident = list(range(k))
    if symmetry == "reversible":
        perms = [ident, ident[::-1]]
    elif symmetry == "cyclic":
        perms = [[(i + s) % k for i in range(k)] for s in range(k)]
        perms += [p[::-1] for p in perms]
    else:
        perms = [ident]
    return [p + list(range(k, K)) for p in perms]


@pytest.mark.parametrize("which, k", [("simple_ds", 2), ("part_ds", 10)])
def test_ap_kp_sym_is_ap_kp_of_the_best_order(tmp_path, request, which, k):
    """Reverse the keypoints of some predictions of symmetric types. Then
    (1) with the symmetry removed from the ground truth, AP_kp_sym is pycocotools' AP_kp;
    (2) AP_kp_sym equals pycocotools' AP_kp of the predictions each put, by brute force, in the
        allowed order that gives the best OKS with any ground truth of its image and category."""
    ds = request.getfixturevalue(which)
    gt = json.loads((ds / "annotations.json").read_text())
    cats = {c["id"]: c for c in gt["categories"]}
    rng = np.random.default_rng(11)
    preds = _noisy(ds, seed=7)
    for p in preds:
        c = cats[p["category_id"]]
        if c["symmetry"] != "none" and rng.random() < 0.5:
            kp = np.array(p["keypoints"], float).reshape(-1, 3)
            n = c["num_object_keypoints"]
            kp[:n] = kp[:n][::-1]
            p["keypoints"] = kp.reshape(-1).tolist()
    r = _score(tmp_path, preds, ds)["metrics"]
    plain = _cocoeval(gt, preds, "keypoints", k)
    assert r["AP_kp"] == pytest.approx(plain, abs=1e-3)

    nosym = _score(tmp_path, preds, _without_symmetry(ds, tmp_path))["metrics"]
    assert nosym["AP_kp_sym"] == pytest.approx(plain, abs=1e-3)

    by_image: dict[tuple, list] = {}
    for a in gt["annotations"]:
        by_image.setdefault((a["image_id"], a["category_id"]), []).append(a)
    best = copy.deepcopy(preds)
    for p in best:
        c = cats[p["category_id"]]
        kp = np.array(p["keypoints"], float).reshape(-1, 3)
        gts = by_image.get((p["image_id"], p["category_id"]), [])
        orders = _orders(c["symmetry"], c["num_object_keypoints"], k)
        if gts:
            o = max(orders, key=lambda o: max(_oks(kp[o, :2], g) for g in gts))
            p["keypoints"] = kp[o].reshape(-1).tolist()
    brute = _cocoeval(gt, best, "keypoints", k)
    if which == "simple_ds":
        assert brute > plain + 5  # the reversal hurt AP_kp, the best order undoes it
    assert r["AP_kp_sym"] == pytest.approx(brute, abs=1e-3)


def test_iou_clip_and_full_differ_on_the_extra_keypoints(tmp_path, part_ds):
    """The first k keypoints exact, the K - k extra ones flagged present far from the object:
    IoU_clip stays 100, IoU_full drops; flagged absent (v = 0) they are not drawn."""
    gt = json.loads((part_ds / "annotations.json").read_text())
    cats = {c["id"]: c for c in gt["categories"]}
    preds = oracle.predict(part_ds, {})
    assert all(cats[p["category_id"]]["num_object_keypoints"] < 10 for p in preds)
    for p in preds:
        kp = np.array(p["keypoints"], float).reshape(-1, 3)
        n = cats[p["category_id"]]["num_object_keypoints"]
        x, y, w, h = next(a["bbox"] for a in gt["annotations"]
                          if a["image_id"] == p["image_id"] and a["category_id"] == p["category_id"]
                          and a["keypoints"][:3 * n] == p["keypoints"][:3 * n])
        kp[n:, :2] = [min(x + 3 * w + 40, 250), min(y + 3 * h + 40, 250)]  # within the bound, 2 x 128
        kp[n:, 2] = 1
        p["keypoints"] = kp.reshape(-1).tolist()
    m = _score(tmp_path, preds, part_ds)["metrics"]
    assert m["IoU_clip"] == pytest.approx(100.0)
    assert m["IoU_full"] < 60
    for p in preds:
        p["keypoints"][2::3] = [v if i < cats[p["category_id"]]["num_object_keypoints"] else 0
                                for i, v in enumerate(p["keypoints"][2::3])]
    m = _score(tmp_path, preds, part_ds)["metrics"]
    assert m["IoU_full"] == pytest.approx(100.0)


def test_mdist_is_a_mean_over_keypoints_then_over_pairs(tmp_path, part_ds):
    """Keypoint i of object j moved by a different distance d_ij: mDist is the mean over pairs
    of each pair's mean over its k existing keypoints, mDist_std their standard deviation."""
    gt = json.loads((part_ds / "annotations.json").read_text())
    cats = {c["id"]: c for c in gt["categories"]}
    preds = oracle.predict(part_ds, {})
    per_pair = []
    for j, p in enumerate(preds):
        kp = np.array(p["keypoints"], float).reshape(-1, 3)
        n = cats[p["category_id"]]["num_object_keypoints"]
        d = (np.arange(len(kp)) % 4 + 1) * (1 + j % 3)  # 1..12 px, uneven within and across pairs
        kp[:, 1] += d
        p["keypoints"] = kp.reshape(-1).tolist()
        per_pair.append(d[:n].mean())
    m = _score(tmp_path, preds, part_ds)["metrics"]
    assert np.std(per_pair) > 1 and max(per_pair) > np.mean(per_pair) + 1
    assert m["mDist"] == pytest.approx(np.mean(per_pair), abs=1e-3)
    assert m["mDist_std"] == pytest.approx(np.std(per_pair), abs=1e-3)
    assert m["matched"] == pytest.approx(100.0)


# --- constructed cases on a tiny in-memory ground truth -------------------------------------

K = 10


def _rect(x0, y0, x1, y1, size=200):
    m = np.zeros((size, size), np.uint8)
    m[y0:y1, x0:x1] = 1
    return m


def _rle(m):
    r = mask_utils.encode(np.asfortranarray(m))
    return {"size": list(r["size"]), "counts": r["counts"].decode()}


def _category(cid, name, k=4, manifold="line", symmetry="none"):
    return {"id": cid, "name": name, "supercategory": "object",
            "keypoints": [f"kp{i}" for i in range(1, K + 1)], "skeleton": [[i, i + 1] for i in range(1, k)],
            "manifold": manifold, "symmetry": symmetry, "num_object_keypoints": k}


def _ann(aid, cid, mask, kps):
    kps = np.asarray(kps, float)
    k = len(kps)
    full = np.zeros((K, 3))
    full[:k, :2], full[:k, 2] = kps, 2
    full[k:, :2] = kps.mean(axis=0)
    ys, xs = np.nonzero(mask)
    return {"id": aid, "image_id": 0, "category_id": cid, "iscrowd": 0, "area": int(mask.sum()),
            "bbox": [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1),
                     int(ys.max() - ys.min() + 1)],
            "segmentation": _rle(mask), "keypoints": full.reshape(-1).tolist(), "num_keypoints": k}


def _subset(tmp_path, anns, cats):
    root = tmp_path / "tiny"
    (root / "test").mkdir(parents=True, exist_ok=True)
    (root / "dataset.json").write_text(json.dumps({"num_keypoints": K, "oks_sigma": 0.05}))
    coco = {"info": {"split": "tiny", "subset": "test"},
            "images": [{"id": 0, "file_name": "images/000000.png", "width": 200, "height": 200}],
            "annotations": anns, "categories": cats}
    (root / "test" / "annotations.json").write_text(json.dumps(coco))
    return root / "test"


def _pred(cid, score, mask, kps):
    kps = np.asarray(kps, float)
    full = np.zeros((K, 3))
    full[: len(kps), :2], full[: len(kps), 2] = kps, 2
    return {"image_id": 0, "category_id": cid, "score": score, "segmentation": _rle(mask),
            "keypoints": full.reshape(-1).tolist()}


LINE = [(40, 30), (40, 50), (40, 70), (40, 90)]  # inside the rectangle (20..60) x (20..100)


def test_match_threshold_is_half_mask_iou(tmp_path):
    gt_mask = _rect(20, 20, 60, 100)  # 40 wide: IoU with a copy moved by s columns = (40-s)/(40+s)
    ds = _subset(tmp_path, [_ann(1, 1, gt_mask, LINE)], [_category(1, "a")])
    for s, matched in ((12, True), (15, False)):  # IoU 0.538 and 0.455
        moved = _rect(20 + s, 20, 60 + s, 100)
        m = _score(tmp_path, [_pred(1, 0.9, moved, LINE)], ds)["metrics"]
        assert (m["matched"] == 100.0) is matched, s
        assert (m["mDist"] is not None) is matched


def test_match_needs_the_category_unless_class_agnostic(tmp_path):
    gt_mask = _rect(20, 20, 60, 100)
    ds = _subset(tmp_path, [_ann(1, 1, gt_mask, LINE)], [_category(1, "a"), _category(2, "b")])
    wrong = [_pred(2, 0.9, gt_mask, LINE)]
    assert _score(tmp_path, wrong, ds)["metrics"]["matched"] == 0
    assert _score(tmp_path, wrong, ds, class_agnostic=True)["metrics"]["matched"] == 100.0


def test_each_prediction_is_of_the_object_it_overlaps_most_and_the_first_is_its_candidate(tmp_path):
    """Two ground truths A (left) and B (right). Prediction P1 (score 0.9) overlaps B most,
    P2 (0.8) overlaps B even more and A less (>= 0.5 both); P3 (0.7) is an exact copy of A.
    Metric 1.4: each is of the object it overlaps most, whatever the others are: P1 and P2 of B
    (P1, the first by score, its candidate; P2 a false positive), P3 of A. Metric 1.3's greedy
    matching gave P2 to A (B taken) and left P3 unmatched. Each prediction's keypoints are its
    own distance off, so mDist tells which pairs were made."""
    a, b = _rect(20, 20, 80, 100), _rect(60, 20, 120, 100)  # A and B overlap in columns 60..80
    ds = _subset(tmp_path, [_ann(1, 1, a, LINE), _ann(2, 1, b, [(x + 60, y) for x, y in LINE])],
                 [_category(1, "a")])
    p1 = _pred(1, 0.9, _rect(50, 20, 120, 100), [(x + 61, y) for x, y in LINE])  # B 0.86, A 0.30
    p2 = _pred(1, 0.8, _rect(30, 20, 115, 100), [(x + 2, y) for x, y in LINE])  # B 0.61, A 0.53
    p3 = _pred(1, 0.7, a, [(x + 7, y) for x, y in LINE])  # A 1.0
    rep = _score(tmp_path, [p3, p2, p1], ds)  # file order is not score order
    m = rep["metrics"]
    assert m["matched"] == 100.0 and rep["predictions"]["matched_pairs"] == 2
    assert m["mDist"] == pytest.approx((1 + 7) / 2)  # P1-B 1 px, P3-A 7 px; P2 a false positive
    assert m["mDist_std"] == pytest.approx(3.0)
    # without P1, P2 is B's candidate and P3 still A's: a record's object never moves
    m = _score(tmp_path, [p3, p2], ds)["metrics"]
    # P2 keeps A's line, 58 px off B's
    assert m["matched"] == 100.0 and m["mDist"] == pytest.approx((58 + 7) / 2)


def test_worked_example_of_the_metrics_doc(tmp_path):
    """docs/METRICS.md's bottle: box 40 x 90, w = 6; keypoints moved by (3, 4): mDist 5.0,
    mDist_sym 5.0, IoU_clip 0.327 (a 16x supersampled area gives 0.327), IoU_full = IoU_clip with
    the six extra keypoints absent."""
    gt_kp = [(100, 100), (100, 130), (100, 160), (102, 185)]
    gt_mask = _rect(80, 98, 120, 188)
    assert _ann(1, 1, gt_mask, gt_kp)["bbox"][2:] == [40, 90]
    assert line_width([80, 98, 40, 90]) == 6
    ds = _subset(tmp_path, [_ann(1, 1, gt_mask, gt_kp)], [_category(1, "bottle")])
    pred_mask = _rect(84, 98, 124, 188)  # IoU 36/44 = 0.82
    pred = _pred(1, 0.9, pred_mask, [(x + 3, y + 4) for x, y in gt_kp])
    pred["keypoints"][3 * 4 + 2::3] = [0] * 6  # the six extra keypoints flagged absent
    r = _score(tmp_path, [pred], ds)["metrics"]
    assert r["mDist"] == pytest.approx(5.0) and r["mDist_sym"] == pytest.approx(5.0)
    assert r["IoU_clip"] == pytest.approx(32.7, abs=0.05)
    assert r["IoU_full"] == pytest.approx(r["IoU_clip"])
    g = np.array(gt_kp, float)
    assert manifold_iou(g, g + [3, 4], "line", 6, 200) == pytest.approx(0.3268, abs=5e-4)


def test_mdist_paper_takes_the_closest_ground_truth_set(tmp_path):
    """mDist_paper (the paper's distance): every prediction against the ground-truth keypoint
    set of its image nearest to it on average, whatever the masks or categories say."""
    a, b = _rect(20, 20, 80, 100), _rect(60, 20, 120, 100)
    kb = [(x + 60, y) for x, y in LINE]
    ds = _subset(tmp_path, [_ann(1, 1, a, LINE), _ann(2, 2, b, kb)], [_category(1, "a"), _category(2, "b")])
    preds = [
        _pred(1, 0.9, a, [(x + 3, y + 4) for x, y in LINE]),   # on A: 5 px
        _pred(1, 0.8, a, [(x - 2, y) for x, y in kb]),          # A's mask and class, B's keypoints: 2 px
        _pred(2, 0.1, b, [(x + 30, y) for x, y in LINE]),       # between them: 30 px to both
    ]
    r = _score(tmp_path, preds, ds)
    assert r["metrics"]["mDist_paper"] == pytest.approx((5 + 2 + 30) / 3, abs=1e-4)  # reports round to 1e-4
    assert r["per_category"]["b"]["mDist_paper"] == pytest.approx(2.0)  # by the nearest's category
    assert r["metrics"]["mDist"] == pytest.approx((5 + 30) / 2)  # matched by mask and class: P1-A, P3-B


@pytest.mark.parametrize("which", ["part_ds", "simple_ds"])
def test_report_counts_and_means_follow_from_constructed_pairs(tmp_path, request, which):
    """Truth as predictions, every real keypoint moved by (3, 4) px (padding left where it is) and
    every third object of each category left out: per category, matched is the share kept and
    mDist 5 px exactly (a mean that counted Part's padding would fall below 5); overall, matched
    is the objects' share and mDist the pairs-weighted mean of the categories'."""
    ds = request.getfixturevalue(which)
    coco = json.loads((ds / "annotations.json").read_text())
    k_of = {c["id"]: c["num_object_keypoints"] for c in coco["categories"]}
    name = {c["id"]: c["name"] for c in coco["categories"]}
    preds = oracle.predict(ds, {})
    kept, total = {}, {}
    out = []
    for p in sorted(preds, key=lambda p: (p["category_id"], p["image_id"], p["bbox"])):
        c = p["category_id"]
        total[c] = total.get(c, 0) + 1
        if total[c] % 3 == 0:
            continue
        kept[c] = kept.get(c, 0) + 1
        kp = list(p["keypoints"])
        for j in range(k_of[c]):
            kp[3 * j] += 3.0
            kp[3 * j + 1] += 4.0
        out.append({**p, "keypoints": kp})
    rep = _score(tmp_path, out, ds)
    objects = 0
    pairs = 0
    weighted = 0.0
    for c, n in total.items():
        per = rep["per_category"][name[c]]
        assert per["objects"] == n
        assert per["matched"] == pytest.approx(100 * kept.get(c, 0) / n, abs=1e-3)
        if kept.get(c):
            assert per["mDist"] == pytest.approx(5.0, abs=2e-3)
        objects += n
        pairs += kept.get(c, 0)
        weighted += kept.get(c, 0) * (per["mDist"] or 0.0)
    assert rep["dataset"]["objects"] == objects == len(preds)
    assert rep["dataset"]["images"] == len(coco["images"])
    assert rep["predictions"]["records"] == rep["predictions"]["with_keypoints"] == len(out)
    assert rep["predictions"]["matched_pairs"] == pairs
    assert rep["metrics"]["matched"] == pytest.approx(100 * pairs / objects, abs=1e-3)
    assert rep["metrics"]["mDist"] == pytest.approx(weighted / pairs, abs=2e-3)


def _box_candidates(gts: list[dict], preds: list[dict], class_agnostic: bool) -> int:
    """Objects with a candidate, counted independently (metric 1.4's rule): per image, each
    prediction is of the ground truth of the largest box IoU (same category unless
    class-agnostic; the first on a tie) if it is >= 0.5, whatever the other predictions are;
    an object with one or more predictions of it is matched once. Box IoU of [x, y, w, h]
    written out."""
    def iou(a, b):
        ix = max(0.0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
        iy = max(0.0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
        inter = ix * iy
        union = a[2] * a[3] + b[2] * b[3] - inter
        return inter / union if union > 0 else 0.0

    found = set()
    for p in preds:
        best, arg = -1.0, None
        for x in gts:
            other_class = not class_agnostic and x["category_id"] != p["category_id"]
            if x["image_id"] != p["image_id"] or other_class:
                continue
            v = iou(p["bbox"], x["bbox"])
            if v > best:
                best, arg = v, x["id"]
        if arg is not None and best >= 0.5:
            found.add(arg)
    return len(found)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.floats(0.0, 0.6), st.integers(0, 2**31), st.booleans())
def test_box_only_predictions_are_matched_by_box_iou(part_ds, tmp_path_factory, shift, seed, agnostic):
    """Box-only predictions (no mask): the truth's boxes moved right by `shift` of their width,
    with random scores and categories changed for some: the objects the scorer pairs are those an
    independent box-IoU assignment finds (same box IoU (1 - s) / (1 + s) >= 0.5 iff s <= 1/3)."""
    rng = np.random.default_rng(seed)
    coco = json.loads((part_ds / "annotations.json").read_text())
    cats = [c["id"] for c in coco["categories"]]
    preds = []
    for a in coco["annotations"]:
        x, y, w, h = a["bbox"]
        cid = a["category_id"] if rng.random() < 0.8 else int(rng.choice(cats))
        preds.append({"image_id": a["image_id"], "category_id": cid, "score": float(rng.random()),
                      "bbox": [x + shift * w, y, w, h], "keypoints": a["keypoints"]})
    rep = _score(tmp_path_factory.mktemp("box"), preds, part_ds, class_agnostic=agnostic)
    want = _box_candidates(coco["annotations"], preds, agnostic)
    assert rep["predictions"]["matched_pairs"] == want
    if shift == 0.0 and agnostic:
        assert want == len(preds)  # every object finds its own box


@pytest.mark.parametrize("agnostic", [False, True])
def test_ap_kp_sym_takes_each_truths_own_symmetry_even_class_agnostic(tmp_path, part_ds, agnostic):
    """Part mixes a reversible type (can) with ordered ones. Truth as predictions with the can's
    keypoints read backwards: AP_kp_sym stays 100 (the can may be read either way), AP_kp drops;
    the bottle's read backwards instead: AP_kp_sym drops too (a bottle has one order). Class-
    agnostic scoring merges the categories but not their symmetries."""
    coco = json.loads((part_ds / "annotations.json").read_text())
    cat = {c["name"]: c for c in coco["categories"]}
    preds = oracle.predict(part_ds, {})

    def backwards(name):
        out = []
        for p in preds:
            p = dict(p)
            if p["category_id"] == cat[name]["id"]:
                k = cat[name]["num_object_keypoints"]
                kp = np.asarray(p["keypoints"], float).reshape(-1, 3)
                kp[:k] = kp[:k][::-1]
                p["keypoints"] = kp.reshape(-1).tolist()
            out.append(p)
        return out

    can = _score(tmp_path, backwards("can"), part_ds, class_agnostic=agnostic)["metrics"]
    bottle = _score(tmp_path, backwards("bottle"), part_ds, class_agnostic=agnostic)["metrics"]
    present = {a["category_id"] for a in coco["annotations"]}
    assert {cat["can"]["id"], cat["bottle"]["id"]} <= present
    assert can["AP_kp_sym"] == pytest.approx(100.0) and can["AP_kp"] < 100.0
    assert bottle["AP_kp_sym"] < 100.0 and bottle["AP_kp"] < 100.0


# -- AP_manifold: each detection's object decided once, the manifold IoU at each threshold --

A_MASK, B_MASK = _rect(20, 20, 60, 100), _rect(120, 20, 160, 100)


def _two_objects(tmp_path):
    """Two bottles (4-point vertical lines, boxes 40 x 80: w = 6) far apart."""
    a = _ann(1, 1, A_MASK, LINE)
    b = _ann(2, 1, B_MASK, [(x + 100, y) for x, y in LINE])
    return _subset(tmp_path, [a, b], [_category(1, "bottle")]), [LINE, [(x + 100, y) for x, y in LINE]]


def test_ap_manifold_is_100_for_one_perfect_prediction_per_object_and_blind_to_scores(tmp_path):
    ds, lines = _two_objects(tmp_path)
    masks = (A_MASK, B_MASK)
    perfect = [_pred(1, s, m, kp) for s, m, kp in zip((0.9, 0.8), masks, lines, strict=True)]
    assert _score(tmp_path, perfect, ds)["metrics"]["AP_manifold"] == pytest.approx(100.0)
    # a wrong detection *above* the right ones costs precision; below them, nothing
    wrong = [(x + 5, y + 7) for x, y in LINE]
    below = perfect + [_pred(1, 0.1, _rect(0, 150, 10, 160), wrong)]
    above = perfect + [_pred(1, 0.95, _rect(0, 150, 10, 160), wrong)]
    assert _score(tmp_path, below, ds)["metrics"]["AP_manifold"] == pytest.approx(100.0)
    assert _score(tmp_path, above, ds)["metrics"]["AP_manifold"] < 90
    # a duplicate of a right detection at a lower score, and all scores halved: nothing changes
    noisy = [_pred(1, 0.7, A_MASK, [(x + 1.5, y) for x, y in lines[0]]),
             _pred(1, 0.6, B_MASK, [(x, y + 2.5) for x, y in lines[1]])]
    base = _score(tmp_path, noisy, ds)["metrics"]["AP_manifold"]
    assert 0 < base < 100
    dup = noisy + [{**noisy[0], "score": 0.3}]
    assert _score(tmp_path, dup, ds)["metrics"]["AP_manifold"] == pytest.approx(base)
    halved = [{**p, "score": p["score"] / 2} for p in noisy]
    assert _score(tmp_path, halved, ds)["metrics"]["AP_manifold"] == pytest.approx(base)


def test_a_second_detection_of_an_object_cannot_pass_where_the_first_failed(tmp_path):
    """The gaming that metric 1.2 let through: a copy of a detection with better keypoints at a
    lower score re-matched the object at the thresholds the first failed. Now the object is the
    first detection's; the copy is a false positive at every threshold, whatever its keypoints."""
    ds, lines = _two_objects(tmp_path)
    poor = [_pred(1, 0.9, A_MASK, [(x + 1.5, y) for x, y in lines[0]]),
            _pred(1, 0.8, B_MASK, [(x + 1.5, y) for x, y in lines[1]])]
    base = _score(tmp_path, poor, ds)["metrics"]["AP_manifold"]
    assert 0 < base < 100
    copies = [_pred(1, 0.5 - 0.01 * n, m, kp) for n, (m, kp) in enumerate(zip((A_MASK, B_MASK), lines,
                                                                              strict=True))]
    assert _score(tmp_path, poor + copies, ds)["metrics"]["AP_manifold"] <= base
    # ... and the right keypoints in a tiny box of their own, at any score, are no detection
    tiny = [_pred(1, sc, _rect(int(kp[0][0]), int(kp[0][1]), int(kp[0][0]) + 1, int(kp[0][1]) + 1), kp)
            for sc in (0.95, 0.05) for kp in lines]
    assert _score(tmp_path, poor + tiny, ds)["metrics"]["AP_manifold"] < base


def test_ap_manifold_counts_the_thresholds_a_single_prediction_passes(tmp_path):
    """One object, one prediction: precision 1 at every IoU threshold the pair's IoU reaches and
    no detection at the others, so AP = 100 x (thresholds 0.50:0.05:0.95 at or below its IoU) /
    10, the IoU taken from a 16 x 16 supersampling of the two regions (tests/test_score.py)."""
    from tests.test_score import _supersampled_iou

    ds = _subset(tmp_path, [_ann(1, 1, A_MASK, LINE)], [_category(1, "bottle")])
    g = np.array(LINE, float)
    seen = set()
    for dx in (0.25, 0.45, 0.8, 1.2, 1.85, 3.1):
        iou = _supersampled_iou(g, g + [dx, 0], "line", 6)
        passed = int(np.sum(np.linspace(0.5, 0.95, 10) <= iou + 1e-9))
        if any(abs(iou - t) < 0.01 for t in np.linspace(0.5, 0.95, 10)):
            continue  # too near a threshold for a reference within 1 point to decide it
        pred = _pred(1, 0.9, A_MASK, [(x + dx, y) for x, y in LINE])
        assert _score(tmp_path, [pred], ds)["metrics"]["AP_manifold"] == pytest.approx(10.0 * passed), dx
        seen.add(passed)
    assert len(seen) >= 5


def test_ap_manifold_per_class_and_class_agnostic(tmp_path):
    """A perfect manifold under the wrong category: 0 per class, 100 class-agnostic; the report
    gives both whichever mode is asked for, and the ranked one is class-agnostic."""
    ds = _subset(tmp_path, [_ann(1, 1, A_MASK, LINE)], [_category(1, "a"), _category(2, "b")])
    pred = _pred(2, 0.9, A_MASK, LINE)
    for agnostic in (False, True):
        rep = _score(tmp_path, [pred], ds, class_agnostic=agnostic)
        assert rep["metrics"]["AP_manifold"] == (pytest.approx(100.0) if agnostic else 0.0)
        assert rep["ranking"] == {"mode": "class_agnostic", "AP_manifold_per_class": 0.0,
                                  "AP_manifold_class_agnostic": pytest.approx(100.0)}


def _noisy_records(ds, seed):
    """The ground truth of subset `ds` and noisy predictions of it, read as the scorer reads a file."""
    from graspme_bench.score.api import load_predictions
    from graspme_bench.score.groundtruth import load_ground_truth

    gt = load_ground_truth(ds)
    path = ds.parent / f"noisy-{seed}.json"
    path.write_text(json.dumps(_noisy(ds, seed=seed)))
    try:
        return gt, load_predictions(path, gt).records
    finally:
        path.unlink()


@pytest.mark.parametrize("which", ["part_ds", "simple_ds"])
def test_ap_manifold_accumulates_as_pycocotools_does(request, which):
    """The accumulation against pycocotools' own COCOeval.accumulate: its evaluateImg results
    (dtMatches, dtIgnore, gtIgnore, scores) built from the scorer's pairs and IoUs, one threshold
    row per IoU threshold, then accumulated and averaged by pycocotools."""
    from graspme_bench.score import manifold
    from graspme_bench.score.manifold_ap import ap_manifold, pair_ious

    ds = request.getfixturevalue(which)
    gt, records = _noisy_records(ds, seed=3)
    thr = np.linspace(0.5, 0.95, 10)
    for agnostic in (False, True):
        ours, per_cat = ap_manifold(gt, records, agnostic)
        pairs = manifold.match(gt, records, agnostic)
        ious = pair_ious(gt, pairs)
        of = {p.pred["_index"]: p for p in pairs}
        cats = [1] if agnostic else sorted(gt.categories)
        img_ids = sorted(gt.images)
        E = COCOeval(iouType="keypoints")
        E.params.imgIds, E.params.catIds = img_ids, cats
        E.params.iouThrs = thr
        E.params.areaRng, E.params.areaRngLbl, E.params.maxDets = [[0, 1e10]], ["all"], [100]
        E.params.useCats = 1
        evals = []
        for c in cats:
            for im in img_ids:
                g = [a for a in gt.coco["annotations"] if a["image_id"] == im
                     and (agnostic or a["category_id"] == c)]
                d = sorted([r for r in records if r["image_id"] == im
                            and (agnostic or r["category_id"] == c)], key=lambda r: -r["score"])
                if not g and not d:
                    evals.append(None)
                    continue
                gid = {a["id"]: n + 1 for n, a in enumerate(g)}
                matches = np.zeros((len(thr), len(d)))
                for i, r in enumerate(d):
                    p = of.get(r["_index"])
                    if p is not None:
                        matches[:, i] = np.where(ious[r["_index"], p.gt["id"]] >= thr, gid[p.gt["id"]], 0)
                evals.append({"image_id": im, "category_id": c, "aRng": [0, 1e10], "maxDet": 100,
                              "dtIds": [r["_index"] for r in d], "gtIds": list(gid),
                              "dtMatches": matches, "gtMatches": np.zeros((len(thr), len(g))),
                              "dtScores": [r["score"] for r in d], "gtIgnore": np.zeros(len(g)),
                              "dtIgnore": np.zeros((len(thr), len(d)))})
        E.evalImgs = evals
        E._paramsEval = copy.deepcopy(E.params)
        with contextlib.redirect_stdout(io.StringIO()):
            E.accumulate()
        prec = E.eval["precision"][:, :, :, 0, 0]
        assert 0 < ours < 100 and ours == pytest.approx(100 * prec[prec > -1].mean(), abs=1e-9)
        for k, c in enumerate(cats if not agnostic else []):
            pk = prec[:, :, k]
            assert per_cat[c] == (None if not (pk > -1).any() else pytest.approx(100 * pk[pk > -1].mean()))


def _imperfect(gt, rng):
    """Imperfect predictions of ground truth `gt`: every object found with probability 0.8, its
    keypoints moved 0-6 px, a wrong category one time in five, its mask its own or a neighbour's;
    random scores (some equal)."""
    out = []
    cats = sorted(gt.categories)
    for a in gt.coco["annotations"]:
        if rng.random() > 0.8:
            continue
        kp = np.asarray(a["keypoints"], float).reshape(-1, 3)
        kp[:, :2] += rng.normal(0, rng.uniform(0, 6), (len(kp), 2))
        cid = int(rng.choice(cats)) if rng.random() < 0.2 else a["category_id"]
        out.append({"image_id": a["image_id"], "category_id": cid, "score": float(rng.choice([0.3, 0.5, 0.9])
                    if rng.random() < 0.3 else rng.random()), "segmentation": a["segmentation"],
                    "keypoints": kp.reshape(-1).tolist()})
    return out


def _additions(gt, preds, rng, kind):
    """Detections that find no object the others missed, of one kind, at scores below, among or
    above the others': `duplicate` (a detection again, other keypoints, below it: it can only
    find what the first did), `junk` (a 1 x 1 px box anywhere carrying an object's keypoints,
    jittered: it overlaps no object by 0.5), `category` (a detection again in another category,
    below it: class-agnostic, the same object)."""
    out = []
    for p in preds:
        kp = np.asarray(p["keypoints"], float).reshape(-1, 3)
        for _ in range(int(rng.integers(1, 4))):
            moved = kp.copy()
            moved[:, :2] += rng.normal(0, rng.uniform(0.2, 4), (len(kp), 2))
            if kind == "junk":
                x, y = (float(v) for v in rng.uniform(0, 120, 2))
                out.append({"image_id": p["image_id"], "category_id": p["category_id"],
                            "score": float(rng.random()), "bbox": [x, y, 1.0, 1.0],
                            "keypoints": moved.reshape(-1).tolist()})
            else:
                cid = p["category_id"] if kind == "duplicate" else int(rng.choice(sorted(gt.categories)))
                out.append({**p, "category_id": cid, "score": p["score"] * float(rng.uniform(0.2, 1.0)),
                            "keypoints": moved.reshape(-1).tolist()})
    return out


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), kind=st.sampled_from(["duplicate", "junk", "category"]))
def test_adding_detections_never_raises_ap_manifold(part_ds, seed, kind):
    """Property: for random imperfect predictions, adding detections that find no object the
    others missed (duplicates with other keypoints, junk in 1 x 1 px boxes carrying plausible
    keypoints, copies in other categories), at random scores, never raises AP_manifold: per
    class for duplicates and junk, class-agnostic (the ranked mode) for all three. COCO's
    AP_kp, which a submitter can raise this way, is shown rising on the same additions at
    least once in tests below."""
    from graspme_bench.score.api import score_records
    from graspme_bench.score.groundtruth import load_ground_truth

    gt = load_ground_truth(part_ds)
    rng = np.random.default_rng(seed)
    preds = _imperfect(gt, rng)
    more = preds + _additions(gt, preds, rng, kind)
    rng.shuffle(more)
    for agnostic in ((True,) if kind == "category" else (False, True)):
        base = score_records(preds, data=part_ds, class_agnostic=agnostic)["metrics"]["AP_manifold"]
        after = score_records(more, data=part_ds, class_agnostic=agnostic)["metrics"]["AP_manifold"]
        assert after <= base + 1e-9, (kind, agnostic, base, after)


def test_coco_keypoint_ap_can_be_raised_by_copies_and_ap_manifold_cannot(part_ds):
    """What METRICS.md says a submitter can raise by adding detections: COCO's AP_kp (a copy
    re-matches at the thresholds where the first failed). Shown on jittered copies of shifted
    predictions, beside AP_manifold on the same files."""
    from graspme_bench.score.api import score_records
    from graspme_bench.score.groundtruth import load_ground_truth

    gt = load_ground_truth(part_ds)
    rng = np.random.default_rng(11)
    preds, area = [], []
    for a in gt.coco["annotations"]:
        kp = np.asarray(a["keypoints"], float).reshape(-1, 3)
        kp[:, :2] += np.array([0.1, 0.05]) * np.sqrt(a["area"])  # COCO's scale: OKS well under 1
        preds.append({"image_id": a["image_id"], "category_id": a["category_id"], "score": 0.9,
                      "segmentation": a["segmentation"], "keypoints": kp.reshape(-1).tolist()})
        area.append(a["area"])
    copies = []
    for p, size in zip(preds, area, strict=True):
        for n in range(5):
            kp = np.asarray(p["keypoints"], float).reshape(-1, 3)
            kp[:, :2] += rng.normal(0, 0.06, (len(kp), 2)) * np.sqrt(size)
            copies.append({**p, "score": 0.5 - 0.01 * n, "keypoints": kp.reshape(-1).tolist()})
    for agnostic in (False, True):
        base = score_records(preds, data=part_ds, class_agnostic=agnostic)["metrics"]
        more = score_records(preds + copies, data=part_ds, class_agnostic=agnostic)["metrics"]
        assert 5 < base["AP_kp"] < 95 and more["AP_kp"] > base["AP_kp"] + 1
        assert more["AP_manifold"] <= base["AP_manifold"] + 1e-9


@pytest.mark.parametrize("agnostic", [False, True])
def test_a_permuted_file_scores_the_same(part_ds, agnostic):
    """Equal scores are ordered by content, not by the file: the random baseline's records (all
    score 1) and noisy predictions with many equal scores, shuffled, give the same report."""
    from graspme_bench.baselines.random_keypoints import plugin as random_plugin
    from graspme_bench.score.api import score_records
    from graspme_bench.score.groundtruth import load_ground_truth

    gt = load_ground_truth(part_ds)
    rng = np.random.default_rng(5)
    tied = [{**p, "score": float(rng.choice([0.25, 0.5]))} for p in _imperfect(gt, rng)]
    tied += _additions(gt, tied, rng, "duplicate")
    sets = [tied, random_plugin.predict(part_ds, {"seed": 0, "boxes": None})]
    assert all(len({(p["image_id"], p["score"]) for p in s}) < len(s) for s in sets)  # ties there
    for preds in sets:
        first = score_records(preds, data=part_ds, class_agnostic=agnostic)
        for n in range(2):
            shuffled = list(preds)
            np.random.default_rng(n).shuffle(shuffled)
            again = score_records(shuffled, data=part_ds, class_agnostic=agnostic)
            assert again["metrics"] == first["metrics"] and again["per_category"] == first["per_category"]
            assert again["ranking"] == first["ranking"]


@pytest.mark.parametrize("score_min", [0.3, 0.5, 0.8])
def test_the_operating_point_is_the_file_cut_at_score_min(tmp_path, part_ds, score_min):
    """The figures at --score-min equal those of the same file with the lower detections
    removed and scored from scratch; and detections below it cannot change them."""
    preds = _noisy(part_ds, seed=4)
    rep = _score(tmp_path, preds, part_ds, score_min=score_min)
    cut = _score(tmp_path, [p for p in preds if p["score"] >= score_min], part_ds)
    op = rep["operating_point"]
    assert op["score_min"] == score_min and op["detections"] == sum(p["score"] >= score_min for p in preds)
    for k, v in op["metrics"].items():
        assert v == pytest.approx(cut["metrics"][k], abs=1e-9), k
    junk = [{**p, "score": score_min / 2, "keypoints": [v + 3 for v in p["keypoints"]]} for p in preds[:40]]
    more = _score(tmp_path, preds + junk, part_ds, score_min=score_min)["operating_point"]["metrics"]
    assert more == op["metrics"]
    assert rep["metrics"]["matched"] >= op["metrics"]["matched"]


@pytest.mark.parametrize("agnostic", [False, True])
def test_the_matching_from_kept_class_agnostic_ious_equals_a_fresh_one(part_ds, agnostic):
    """The other mode's matching, made from the segm evaluation's class-agnostic mask IoUs with
    other categories' pairs set to 0, equals the matching computed from scratch, pair for pair."""
    from graspme_bench.score import coco, manifold

    gt, records = _noisy_records(part_ds, seed=6)
    for r in records[::3]:  # wrong categories, so that the two modes differ
        r["category_id"] = sorted(gt.categories)[0]
    kept: dict = {}
    coco.evaluate(gt, records, "segm", True, keep_ious=kept)
    fast = manifold.match(gt, records, agnostic, kept, ious_class_agnostic=True)
    slow = manifold.match(gt, records, agnostic)
    assert len(fast) > 10
    assert [(p.pred["_index"], p.gt["id"]) for p in fast] == [(p.pred["_index"], p.gt["id"]) for p in slow]


def _mask_candidate_pairs(gts: list[dict], preds: list[dict], class_agnostic: bool) -> list[tuple[int, int]]:
    """(prediction index, ground-truth id) pairs formed independently by metric 1.4's rule: per
    image, each prediction is of the ground truth of the largest mask IoU (the first on a tie;
    same category unless class-agnostic) if it is >= 0.5, whatever the other predictions are;
    an object's pair is its first prediction by descending score (ties by list order, the
    canonical one). IoUs of the decoded masks counted pixel by pixel."""
    decoded = {x["id"]: mask_utils.decode(x["segmentation"]).astype(bool) for x in gts}
    first: dict[int, tuple[float, int]] = {}  # ground-truth id -> (-score, prediction index)
    for i, p in enumerate(preds):
        pm = mask_utils.decode(p["segmentation"]).astype(bool)
        best, arg = -1.0, None
        for x in gts:
            other_class = not class_agnostic and x["category_id"] != p["category_id"]
            if x["image_id"] != p["image_id"] or other_class:
                continue
            union = (pm | decoded[x["id"]]).sum()
            v = (pm & decoded[x["id"]]).sum() / union if union else 0.0
            if v > best:
                best, arg = v, x["id"]
        if arg is not None and best >= 0.5:
            first[arg] = min(first.get(arg, (np.inf, 0)), (-p["score"], i))
    return [(i, gid) for gid, (_, i) in first.items()]


@pytest.mark.parametrize("agnostic", [False, True])
def test_mask_matching_equals_an_independent_assignment(part_ds, agnostic):
    """The matching takes the segm evaluation's mask IoUs (not computed again): its pairs are
    those of an independent assignment on decoded masks, and of its own path that computes
    the IoUs itself, in the same order; with score ties, copies of a detection, and detections
    of the wrong category."""
    from graspme_bench.score import coco as coco_ap
    from graspme_bench.score import manifold
    from graspme_bench.score.groundtruth import load_ground_truth
    from graspme_bench.score.validate import validate_records

    preds = _noisy(part_ds, seed=5)
    preds += [dict(p) for p in preds[::7]]  # copies: same score, same mask
    for p in preds[::5]:
        p["score"] = 0.5  # ties across objects of an image
    preds = json.loads(json.dumps(preds))  # as a file holds them
    gt = load_ground_truth(part_ds)
    recs, _ = validate_records(preds, gt.images, set(gt.categories), gt.num_keypoints)
    kept: dict = {}
    coco_ap.evaluate(gt, recs, "segm", agnostic, keep_ious=kept)
    assert kept
    fast = manifold.match(gt, recs, agnostic, kept)
    slow = manifold.match(gt, recs, agnostic)
    got = [(p.pred["_index"], p.gt["id"]) for p in fast]
    assert got == [(p.pred["_index"], p.gt["id"]) for p in slow]
    # the records in canonical order (equal scores by content: test_a_permuted_file_scores_the_same)
    assert [r["_index"] for r in recs] == list(range(len(recs)))
    assert sorted(got) == sorted(_mask_candidate_pairs(gt.coco["annotations"], recs, agnostic))
    assert len(got) > 0.5 * len(gt.coco["annotations"])


def test_mask_matching_breaks_a_tie_for_the_first_ground_truth(tmp_path):
    """Two ground truths with the same mask, one detection on them: it takes the first in the
    file, whichever order COCO holds them in."""
    m = _rect(20, 20, 60, 100)
    for first, second in ((1, 2), (2, 1)):
        ds = _subset(tmp_path, [_ann(first, 1, m, LINE), _ann(second, 1, m, [(x + 3, y) for x, y in LINE])],
                     [_category(1, "a")])
        r = _score(tmp_path, [_pred(1, 0.9, m, LINE)], ds)
        assert r["metrics"]["matched"] == 50.0 and r["metrics"]["mDist"] == 0.0, (first, second)


@pytest.mark.parametrize("agnostic", [True, False])
def test_a_cross_category_tie_goes_to_the_first_in_the_file(tmp_path, agnostic):
    """Class-agnostic, COCO holds an image's objects by category (its useCats=0 lists category 1's
    before category 2's): a detection on two objects of the same mask still takes the first in
    the file, here of category 2. Per class it takes its own category's."""
    m = _rect(20, 20, 60, 100)
    ds = _subset(tmp_path, [_ann(1, 2, m, LINE), _ann(2, 1, m, [(x + 3, y) for x, y in LINE])],
                 [_category(1, "a"), _category(2, "b")])
    r = _score(tmp_path, [_pred(2, 0.9, m, LINE)], ds, class_agnostic=agnostic)
    assert r["metrics"]["matched"] == 50.0 and r["metrics"]["mDist"] == 0.0


def test_a_bool_is_not_an_image_or_category_id_even_where_it_equals_one(tmp_path):
    """false == 0 and true == 1 in Python: on a subset whose image is 0 and category 1, a
    record naming them with booleans is still refused, naming the field."""
    from graspme_bench.errors import GraspmeError

    m = _rect(20, 20, 60, 100)
    ds = _subset(tmp_path, [_ann(1, 1, m, LINE)], [_category(1, "a")])
    good = _pred(1, 0.9, m, LINE)
    assert _score(tmp_path, [good], ds)["metrics"]["matched"] == 100.0
    for field, value in (("image_id", False), ("category_id", True)):
        with pytest.raises(GraspmeError, match=f"prediction 0: {field} must be an integer"):
            _score(tmp_path, [{**good, field: value}], ds)
    with pytest.raises(GraspmeError, match="prediction 0: score must be a finite number"):
        _score(tmp_path, [{**good, "score": True}], ds)
    kp = list(good["keypoints"])
    kp[2] = True  # a flag of 1, written as true
    with pytest.raises(GraspmeError, match="prediction 0: keypoints"):
        _score(tmp_path, [{**good, "keypoints": kp}], ds)
    with pytest.raises(GraspmeError, match="top level: seed must be an integer >= 0"):
        _score(tmp_path, {"seed": False, "predictions": [good]}, ds)


def test_iou_full_goes_through_the_flagged_keypoints_even_when_as_many_as_clip(tmp_path):
    """A padded type (k = 4 of K = 10): a prediction that flags its first keypoint absent and a
    padding slot present has as many flagged points as IoU_clip takes, but other ones; IoU_full is
    the IoU of the manifold through those (here a kink far off), not IoU_clip's."""
    m = _rect(20, 20, 60, 100)
    ds = _subset(tmp_path, [_ann(1, 1, m, LINE)], [_category(1, "a")])
    p = _pred(1, 0.9, m, LINE)
    kp = np.asarray(p["keypoints"], float).reshape(-1, 3)
    kp[0, 2] = 0
    kp[4] = [150.0, 150.0, 2]
    p["keypoints"] = kp.reshape(-1).tolist()
    r = _score(tmp_path, [p], ds)["metrics"]
    width = line_width(_ann(1, 1, m, LINE)["bbox"])
    want = manifold_iou(np.asarray(LINE, float), kp[[1, 2, 3, 4], :2], "line", width, 200.0)
    assert r["IoU_clip"] == pytest.approx(100.0)
    assert r["IoU_full"] == pytest.approx(100 * want) and want < 0.7


@pytest.mark.parametrize("which", ["simple_ds", "part_ds"])
def test_iou_full_is_never_drawn_through_absent_keypoints(tmp_path, request, which):
    """IoU_full as METRICS.md says: the predicted keypoints flagged v = 0 are never drawn; with
    fewer than 2 present the full region is empty and IoU_full is 0 (the oracle with its last
    keypoint absent on Simple, K = 2; with every keypoint absent on Part), IoU_clip unchanged."""
    ds = request.getfixturevalue(which)
    preds = oracle.predict(ds, {})
    k = len(preds[0]["keypoints"]) // 3
    for p in preds:
        kp = np.asarray(p["keypoints"], float).reshape(-1, 3)
        kp[(k - 1) if k == 2 else slice(None), 2] = 0
        p["keypoints"] = kp.reshape(-1).tolist()
    m = _score(tmp_path, preds, ds)["metrics"]
    assert m["IoU_clip"] == pytest.approx(100.0) and m["IoU_full"] == 0.0
