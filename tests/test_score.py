"""The scorer: oracle = 100, agreement with pycocotools run directly, the manifold metrics on
cases with known answers, and the random baseline's place."""

import contextlib
import copy
import io
import itertools
import json

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from graspme_bench.baselines import registry
from graspme_bench.baselines.oracle import plugin as oracle
from graspme_bench.baselines.random_keypoints import plugin as random_baseline
from graspme_bench.score.api import score_file
from graspme_bench.score.manifold import manifold_iou


def _score(tmp_path, preds, ds, **kw):
    p = tmp_path / "preds.json"
    p.write_text(json.dumps(preds))
    return score_file(p, data=ds, log=lambda m: None, **kw)


@pytest.mark.parametrize("which", ["part_ds", "simple_ds"])
@pytest.mark.parametrize("agnostic", [False, True])
def test_oracle_scores_100(tmp_path, request, which, agnostic):
    ds = request.getfixturevalue(which)
    r = _score(tmp_path, oracle.predict(ds, {}), ds, class_agnostic=agnostic)
    m = r["metrics"]
    for k in ("AP_manifold", "AP_bb", "AP_segm", "AP_kp", "AP_kp_sym", "IoU_clip", "IoU_full", "matched"):
        assert m[k] == pytest.approx(100.0), k
    assert m["mDist"] == 0 and m["mDist_sym"] == 0 and m["IoU_clip_std"] == 0
    for name, c in r["per_category"].items():
        if c["objects"]:
            assert c["IoU_clip"] == pytest.approx(100.0) and c["mDist"] == 0, name
            if not agnostic:
                assert c["AP_kp"] == pytest.approx(100.0) and c["AP_segm"] == pytest.approx(100.0)


def _noisy(ds, seed=0):
    """Jittered boxes and masks, shifted keypoints, misses, false positives, wrong classes."""
    coco = json.loads((ds / "annotations.json").read_text())
    rng = np.random.default_rng(seed)
    cats = [c["id"] for c in coco["categories"]]
    out = []
    for a in coco["annotations"]:
        if rng.random() < 0.2:
            continue  # a miss
        h, w = a["segmentation"]["size"]
        m = np.roll(mask_utils.decode(a["segmentation"]), rng.integers(-2, 3, 2), axis=(0, 1))
        rle = mask_utils.encode(np.asfortranarray(m))
        kp = np.array(a["keypoints"], float).reshape(-1, 3)
        kp[:, :2] += rng.normal(0, 1.5, (len(kp), 2))
        out.append({"image_id": a["image_id"], "score": float(rng.random()),
                    "category_id": a["category_id"] if rng.random() < 0.9 else int(rng.choice(cats)),
                    "bbox": [float(v + rng.normal(0, 1.5)) for v in a["bbox"][:2]] + a["bbox"][2:],
                    "segmentation": {"size": [h, w], "counts": rle["counts"].decode()},
                    "keypoints": kp.reshape(-1).tolist()})
    for im in coco["images"]:
        for _ in range(3):  # false positives
            x, y = rng.uniform(0, im["width"] - 20, 2)
            m = np.zeros((im["height"], im["width"]), np.uint8)
            m[int(y):int(y) + 15, int(x):int(x) + 15] = 1
            rle = mask_utils.encode(np.asfortranarray(m))
            kps = np.concatenate([rng.uniform([x, y], [x + 15, y + 15], (10 if len(cats) > 3 else 2, 2)),
                                  np.ones((10 if len(cats) > 3 else 2, 1))], 1)
            out.append({"image_id": im["id"], "category_id": int(rng.choice(cats)),
                        "score": float(rng.random()), "bbox": [x, y, 15.0, 15.0],
                        "segmentation": {"size": [im["height"], im["width"]],
                                         "counts": rle["counts"].decode()},
                        "keypoints": kps.reshape(-1).tolist()})
    return out


def _pycocotools_direct(ds, preds, iou_type, agnostic, k):
    """COCOeval used by the book, independently of our wrapper."""
    gt = json.loads((ds / "annotations.json").read_text())
    preds = copy.deepcopy(preds)
    if agnostic:
        for a in gt["annotations"]:
            a["category_id"] = 1
        gt["categories"] = [{"id": 1, "name": "object"}]
        for p in preds:
            p["category_id"] = 1
    keep = {"bbox": "bbox", "segm": "segmentation", "keypoints": "keypoints"}[iou_type]
    dts = [{"image_id": p["image_id"], "category_id": p["category_id"], "score": p["score"],
            keep: p[keep]} for p in preds]
    with contextlib.redirect_stdout(io.StringIO()):
        c = COCO()
        c.dataset = gt
        c.createIndex()
        d = c.loadRes(dts)
        E = COCOeval(c, d, iou_type)
        if iou_type == "keypoints":
            E.params.kpt_oks_sigmas = np.full(k, 0.05)
        E.evaluate()
        E.accumulate()
        E.summarize()
    return E.stats[0] * 100


@pytest.mark.parametrize("which, k", [("part_ds", 10), ("simple_ds", 2)])
@pytest.mark.parametrize("agnostic", [False, True])
def test_ap_equals_pycocotools(tmp_path, request, which, k, agnostic):
    ds = request.getfixturevalue(which)
    preds = _noisy(ds)
    m = _score(tmp_path, preds, ds, class_agnostic=agnostic)["metrics"]
    for key, t in (("AP_bb", "bbox"), ("AP_segm", "segm"), ("AP_kp", "keypoints")):
        ref = _pycocotools_direct(ds, preds, t, agnostic, k)
        assert 0 < ref < 100
        assert m[key] == pytest.approx(ref, abs=1e-3), key


def test_shifted_keypoints_give_mdist_5(tmp_path, part_ds):
    preds = oracle.predict(part_ds, {})
    for p in preds:
        kp = np.array(p["keypoints"], float).reshape(-1, 3)
        kp[:, 0] += 3
        kp[:, 1] += 4
        p["keypoints"] = kp.reshape(-1).tolist()
    m = _score(tmp_path, preds, part_ds)["metrics"]
    assert m["mDist"] == pytest.approx(5.0, abs=1e-9) and m["mDist_std"] == pytest.approx(0, abs=1e-9)
    assert m["AP_bb"] == pytest.approx(100) and m["AP_kp"] < 100


def test_reversed_simple_keypoints(tmp_path, simple_ds):
    base = _score(tmp_path, oracle.predict(simple_ds, {}), simple_ds)["metrics"]
    preds = oracle.predict(simple_ds, {})
    for p in preds:
        kp = np.array(p["keypoints"], float).reshape(-1, 3)
        p["keypoints"] = kp[::-1].reshape(-1).tolist()
    m = _score(tmp_path, preds, simple_ds)["metrics"]
    assert m["AP_kp"] < base["AP_kp"] - 20
    assert m["AP_kp_sym"] == pytest.approx(base["AP_kp_sym"])
    assert m["mDist_sym"] == pytest.approx(base["mDist_sym"]) and m["mDist"] > 5


def test_manifold_iou_known_answers():
    w = 6
    a = np.array([[10.0, 50.0], [90.0, 50.0]])
    assert manifold_iou(a, a, "line", w, 512) == pytest.approx(1.0)
    # parallel lines w apart: the bands just touch
    assert manifold_iou(a, a + [0, w], "line", w, 512) < 0.1
    # shifted by w/2: overlap w/2 of a band 3w/2 high (ends aside): about 1/3
    assert manifold_iou(a, a + [0, w / 2], "line", w, 512) == pytest.approx(1 / 3, abs=0.06)
    sq = np.array([[0, 0], [40, 0], [40, 40], [0, 40]], float)
    assert manifold_iou(sq, sq, "surface", 3, 512) == pytest.approx(1.0)
    # a square against the same square moved by half its side: about 1/3
    assert manifold_iou(sq, sq + [20, 0], "surface", 3, 512) == pytest.approx(1 / 3, abs=0.05)
    assert manifold_iou(sq, sq + [200, 0], "surface", 3, 512) == 0.0


def _supersampled_iou(a: np.ndarray, b: np.ndarray, manifold: str, w: float, s: int = 16) -> float:
    """The IoU of the two continuous regions (points within w / 2 of the polyline, plus a
    surface's interior, convex here: inside every edge's half-plane), by counting s x s samples
    per pixel: an independent reference."""
    lo = np.minimum(a.min(0), b.min(0)) - w
    hi = np.maximum(a.max(0), b.max(0)) + w
    xs = np.arange(lo[0], hi[0], 1 / s) + 0.5 / s
    ys = np.arange(lo[1], hi[1], 1 / s) + 0.5 / s
    X, Y = np.meshgrid(xs, ys)

    def region(p):
        ring = np.vstack([p, p[:1]]) if manifold == "surface" else p
        d = np.full(X.shape, np.inf)
        for q0, q1 in zip(ring[:-1], ring[1:], strict=True):
            v = q1 - q0
            t = np.clip(((X - q0[0]) * v[0] + (Y - q0[1]) * v[1]) / (v @ v), 0, 1)
            d = np.minimum(d, np.hypot(X - q0[0] - t * v[0], Y - q0[1] - t * v[1]))
        inside = d <= w / 2
        if manifold == "surface":
            sides = [np.sign((q1[0] - q0[0]) * (Y - q0[1]) - (q1[1] - q0[1]) * (X - q0[0]))
                     for q0, q1 in zip(ring[:-1], ring[1:], strict=True)]
            inside |= np.all(np.array(sides) > 0, axis=0) | np.all(np.array(sides) < 0, axis=0)
        return inside

    A, B = region(a), region(b)
    return float((A & B).sum() / (A | B).sum())


LINES = [[(10, 10), (110, 37)], [(10, 10), (110, 10)], [(10, 10), (60, 45), (110, 12)], [(10, 10), (40, 90)],
         [(20.3, 7.9), (90.6, 61.2), (33.1, 120.7), (140.2, 99.9)]]


@pytest.mark.parametrize("w", range(3, 21))
def test_a_manifold_is_the_same_region_drawn_either_way(w):
    """Reversal of a line, reversal or a cyclic shift of a surface's vertices: IoU 1 exactly
    (metric 1.1 drew with Pillow, whose even widths are offset half a pixel to one side of the
    direction: 0.63-0.90 for widths 4 to 12)."""
    for pts in LINES:
        a = np.array(pts, float)
        assert manifold_iou(a, a[::-1], "line", w, 512) == 1.0, (pts, w)
    quad = np.array([(10, 10), (80, 15.5), (70.2, 70), (12, 60)], float)
    for b in (quad[::-1], np.roll(quad, 1, 0), np.roll(quad, 3, 0), np.roll(quad[::-1], 2, 0)):
        assert manifold_iou(quad, b, "surface", w, 512) == 1.0, w


@pytest.mark.parametrize("w", [3, 4, 6, 9, 12, 20])
def test_shifts_by_plus_and_minus_d_score_alike(w):
    """A prediction moved by +d or by -d from the truth: the same IoU at any angle (to 1e-9: the
    regions' areas, not pixels), and each within 1 point of the IoU of the continuous regions
    supersampled 16 x 16 per pixel (the supersampling's own error: up to 1 point on a 3 px band)."""
    for d in (np.array([0.0, 2.0]), np.array([3.0, 0.0]), np.array([1.5, 2.5]), np.array([1.0, 0.5])):
        for angle in range(0, 181, 15):
            a = np.radians(angle)
            g = np.array([(200, 200), (200 + 60 * np.cos(a), 200 + 60 * np.sin(a))])
            plus, minus = manifold_iou(g, g + d, "line", w, 512), manifold_iou(g, g - d, "line", w, 512)
            assert plus == pytest.approx(minus, abs=1e-9), (angle, w, d)
        for pts in LINES:
            g = np.array(pts, float)
            plus, minus = manifold_iou(g, g + d, "line", w, 512), manifold_iou(g, g - d, "line", w, 512)
            assert plus == pytest.approx(minus, abs=1e-9), (pts, w, d)
            ref = _supersampled_iou(g, g + d, "line", w)
            assert abs(plus - ref) < 0.01, (pts, w, d)


def test_a_surface_interior_follows_the_even_odd_rule():
    """A pentagram surface: its centre (winding 2) is outside the interior, as the even-odd rule
    says; the region's area equals a 12.5 x 12.5 supersampling of band-or-odd-parity (0.1 %)."""
    from graspme_bench.score.region import region

    a = np.radians(90 + 144 * np.arange(5))
    star = np.column_stack([100 + 60 * np.cos(a), 100 + 60 * np.sin(a)])
    w = 4.0
    reg = region(star, "surface", w, 512)
    xs = np.arange(20, 180, 0.08) + 0.04
    X, Y = np.meshgrid(xs, xs)
    odd = np.zeros(X.shape, bool)
    d = np.full(X.shape, np.inf)
    for q0, q1 in zip(star, np.roll(star, -1, 0), strict=True):
        odd ^= ((q0[1] > Y) != (q1[1] > Y)) & (X < (q1[0] - q0[0]) * (Y - q0[1]) / (q1[1] - q0[1]) + q0[0])
        v = q1 - q0
        t = np.clip(((X - q0[0]) * v[0] + (Y - q0[1]) * v[1]) / (v @ v), 0, 1)
        d = np.minimum(d, np.hypot(X - q0[0] - t * v[0], Y - q0[1] - t * v[1]))
    ref = ((d <= w / 2) | odd).sum() * 0.08 ** 2
    assert not odd[len(xs) // 2, len(xs) // 2]  # the centre: even parity
    assert reg.area == pytest.approx(ref, rel=1e-3)


def test_keypoints_far_off_the_image_are_moved_onto_the_bound():
    """The region lives in the image plane, not clipped to the frame; a keypoint given to it
    beyond [-2 * limit, 3 * limit] (limit: the image's larger side) counts as on that bound (the
    scorer refuses such predictions: tests/test_score_input.py)."""
    g = np.array([[100.0, 100.0], [300.0, 100.0]])
    far = np.array([[100.0, 100.0], [1e9, 100.0]])
    bound = np.array([[100.0, 100.0], [1536.0, 100.0]])
    assert manifold_iou(g, far, "line", 6, 512) == manifold_iou(g, bound, "line", 6, 512) > 0.1
    outside = np.array([[-40.0, -30.0], [-10.0, -60.0]])  # wholly outside the frame: still a region
    assert manifold_iou(outside, outside, "line", 6, 512) == 1.0
    assert 0 < manifold_iou(outside, outside + [1, 0], "line", 6, 512) < 1


def _lens(r: float, s: float) -> float:
    """The area two discs of radius r whose centres are s apart share."""
    return 0.0 if s >= 2 * r else 2 * r * r * np.arccos(s / (2 * r)) - s / 2 * np.sqrt(4 * r * r - s * s)


@pytest.mark.parametrize("w", range(3, 21))
def test_manifold_iou_is_exact_against_analytic_regions(w):
    """Against IoUs computed analytically, at every angle 0-90 degrees (and some in between),
    within 0.1 points (measured: 0.04): a straight band with round ends (length 30) against its
    copy moved across (its area 2rL + pi r^2, the shared part L(2r - s) plus a lens) and along
    (the shared part a band shorter by the shift); a disc against a moved disc (a lens); a
    rounded square (a surface) against its copy moved along a side (the shared part the rounded
    rectangle of the overlap)."""
    r, L = w / 2, 30.0
    band = 2 * r * L + np.pi * r * r
    worst = 0.0
    for angle in [*range(0, 91, 5), 7.3, 33.3, 61.9]:
        a = np.radians(angle)
        u, n = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
        p0 = np.array([100.3, 80.7])
        g = np.array([p0, p0 + L * u])
        for s in (0.3, 1.0, 2.2, 0.45 * w, 1.5 * w):
            inter = max(0.0, L * (2 * r - s)) + _lens(r, s)
            for sign in (1, -1):
                worst = max(worst, abs(manifold_iou(g, g + sign * s * n, "line", w, 512)
                                       - inter / (2 * band - inter)))
            inter = _lens(r, s)
            worst = max(worst, abs(manifold_iou(g[:1], g[:1] + s * u, "line", w, 512)
                                   - inter / (2 * np.pi * r * r - inter)))
        for t in (0.5, 3.0, 10.0, 29.0):
            inter = 2 * r * (L - t) + np.pi * r * r
            worst = max(worst, abs(manifold_iou(g, g + t * u, "line", w, 512) - inter / (2 * band - inter)))
        side = 25.0
        sq = p0 + np.array([[0, 0], [side, 0], [side, side], [0, side]]) @ np.array([u, n])
        area = side * side + 4 * side * r + np.pi * r * r
        for t in (0.7, 5.0, 20.0):
            inter = (side - t) * side + 2 * r * ((side - t) + side) + np.pi * r * r
            got = manifold_iou(sq, sq + t * u, "surface", w, 512)
            worst = max(worst, abs(got - inter / (2 * area - inter)))
    assert worst < 0.001, worst


def _convex(p: np.ndarray) -> bool:
    e = np.roll(p, -1, 0) - p
    cross = e[:, 0] * np.roll(e, -1, 0)[:, 1] - e[:, 1] * np.roll(e, -1, 0)[:, 0]
    return bool((cross > 0).all() or (cross < 0).all())


def test_manifold_iou_agrees_with_the_supersampled_area():
    """Random lines (segments at least 10 px) and convex surfaces against moved and reshaped
    copies, widths 3 to 20: within 1 point of the IoU of the continuous regions (16 x 16
    samples per pixel)."""
    quad = np.array([(10, 10), (80, 15.5), (70.2, 70.5), (12, 60)], float)  # vertices on centre rows
    for d in ([2.0, 1.0], [0.0, 5.0], [-3.0, 0.0]):
        assert abs(manifold_iou(quad, quad + d, "surface", 4, 512)
                   - _supersampled_iou(quad, quad + d, "surface", 4)) < 0.01
    rng = np.random.default_rng(7)
    checked = 0
    while checked < 16:
        manifold = ("line", "surface")[checked % 2]
        w = int(rng.integers(3, 21))
        if manifold == "surface":
            angles = np.sort(rng.uniform(0, 2 * np.pi, 4))
            g = 80 + np.column_stack([np.cos(angles), np.sin(angles)]) * rng.uniform(20, 50)
        else:
            g = rng.uniform(10, 150, (int(rng.integers(2, 5)), 2))
        p = g + rng.normal(0, 0.3 * w, g.shape)
        if manifold == "surface" and not (_convex(g) and _convex(p)):
            continue
        if manifold == "line" and np.linalg.norm(np.diff(g, axis=0), axis=1).min() < 10:
            continue
        assert abs(manifold_iou(g, p, manifold, w, 512) - _supersampled_iou(g, p, manifold, w)) < 0.01
        checked += 1


def test_random_keypoints_lie_in_their_boxes_and_each_image_draws_its_own(part_ds):
    """The paper's rule, checked on the output: every keypoint inside its box (x within the
    width, y within the height); and the draws of one image are not another's (each image has
    a seed of its own: the positions within the box differ)."""
    preds = registry.run(random_baseline, part_ds, {"seed": 0})
    rel = {}
    for r in preds:
        x, y, w, h = r["bbox"]
        kp = np.asarray(r["keypoints"]).reshape(-1, 3)
        assert ((kp[:, 0] >= x - 1e-3) & (kp[:, 0] <= x + w + 1e-3)).all(), r
        assert ((kp[:, 1] >= y - 1e-3) & (kp[:, 1] <= y + h + 1e-3)).all(), r
        rel.setdefault(r["image_id"], ((kp[:, :2] - [x, y]) / [max(w, 1e-9), max(h, 1e-9)]).round(2))
    firsts = list(rel.values())
    assert len(firsts) >= 2 and not any(np.array_equal(firsts[0], f) for f in firsts[1:])


def test_random_baseline_far_below_oracle(tmp_path, part_ds):
    r1 = registry.run(random_baseline, part_ds, {"seed": 0})
    r2 = registry.run(random_baseline, part_ds, {"seed": 0})
    assert r1 == r2  # seeded
    rep = _score(tmp_path, r1, part_ds)
    m = rep["metrics"]
    assert m["AP_kp"] < 5 and m["mDist"] > 5 and m["IoU_clip"] < 50 and m["AP_manifold"] < 5
    # it uses the ground-truth boxes: said so, and no AP_bb (100 by construction) is reported
    assert rep["boxes"] == "ground_truth" and m["AP_bb"] is None and m["AP_segm"] is None
    assert any("ground truth's" in n for n in rep["notes"])
    moved = [{**r, "bbox": [r["bbox"][0] + 0.5, *r["bbox"][1:]]} for r in r1]  # no longer the true boxes
    rep = _score(tmp_path, moved, part_ds)
    assert rep["boxes"] == "predicted" and rep["metrics"]["AP_bb"] > 50


def test_random_with_boxes_file(tmp_path, part_ds):
    boxes = tmp_path / "boxes.json"
    boxes.write_text(json.dumps([{k: v for k, v in p.items() if k != "keypoints"}
                                 for p in _noisy(part_ds)]))
    preds = registry.run(random_baseline, part_ds, {"seed": 1, "boxes": boxes})
    assert len(preds) == len(json.loads(boxes.read_text()))


def test_empty_list_scores_zero(tmp_path, part_ds):
    m = _score(tmp_path, [], part_ds)["metrics"]
    assert m["AP_bb"] == m["AP_kp"] == m["AP_segm"] == 0 and m["matched"] == 0


def test_more_than_100_per_image_keeps_the_best(tmp_path, part_ds):
    preds = oracle.predict(part_ds, {})
    extra = [{**preds[0], "score": 0.001, "bbox": [0, 0, 3, 3]} for _ in range(150)]
    r = _score(tmp_path, preds + extra, part_ds)
    assert r["warnings"] and "more than 100" in r["warnings"][0]
    n0 = sum(1 for p in preds if p["image_id"] == preds[0]["image_id"])
    assert r["predictions"]["records"] == len(preds) + 100 - n0
    assert r["metrics"]["AP_kp"] == pytest.approx(100)  # the ground truth kept, the junk cut


def test_wrapper_names_the_ground_truth(tmp_path, part_root):
    p = tmp_path / "w.json"
    p.write_text(json.dumps({"split": "part", "subset": "test", "seed": 0,
                             "predictions": oracle.predict(part_root / "test", {})}))
    r = score_file(p, data=part_root, subset="test", log=lambda m: None)
    assert r["metrics"]["AP_kp"] == pytest.approx(100)
    assert r["predictions"]["sha256"] and r["dataset"]["annotations_sha256"]


@pytest.mark.parametrize("agnostic", [False, True])
def test_both_coco_backends_agree(tmp_path, part_ds, monkeypatch, agnostic):
    pytest.importorskip("faster_coco_eval")
    preds = _noisy(part_ds, seed=3)
    reports = {}
    for backend in ("pycocotools", "faster"):
        monkeypatch.setenv("GRASPME_COCO_BACKEND", backend)
        reports[backend] = _score(tmp_path, preds, part_ds, class_agnostic=agnostic)
    a, b = reports["pycocotools"], reports["faster"]
    for k in ("AP_bb", "AP_segm", "AP_kp", "AP_kp_sym"):
        assert a["metrics"][k] == pytest.approx(b["metrics"][k], abs=1e-4), k
    for name in a["per_category"]:
        for k in ("AP_bb", "AP_segm", "AP_kp", "AP_kp_sym"):
            assert a["per_category"][name][k] == pytest.approx(b["per_category"][name][k], abs=1e-4)


def test_ground_truth_from_the_cache(tmp_path, part_root, monkeypatch):
    """Named by split/subset/seed, the ground truth is generated into the cache once, then reused."""
    import shutil

    import graspme_bench.generate.run as gen
    from graspme_bench.score.api import resolve_ground_truth

    monkeypatch.setenv("GRASPME_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)  # no data/ here: nothing already generated to use instead
    calls = []

    def fake_generate(req, **kw):  # the real one would make all 4,000 scenes
        calls.append(req)
        shutil.copytree(part_root, req.out, dirs_exist_ok=True)

    monkeypatch.setattr(gen, "generate", fake_generate)
    logs = []
    gt = resolve_ground_truth(None, "test", "part", 0, log=logs.append)
    assert len(calls) == 1 and calls[0].split == "part" and calls[0].subsets == ("test",)
    assert calls[0].scenes == 4000 and str(calls[0].out).startswith(str(tmp_path / "cache"))
    assert any("not cached" in m for m in logs)
    again = resolve_ground_truth(None, "test", "part", 0, log=logs.append)
    assert len(calls) == 1 and again.digest == gt.digest


def test_predictions_of_another_subset_are_refused_before_anything_is_generated(tmp_path, part_ds,
                                                                                monkeypatch):
    """Test-subset predictions scored against the official val subset, not yet cached: refused
    on their image ids (known without the data) before the 4,000 scenes are generated."""
    import graspme_bench.generate.run as gen
    from graspme_bench.errors import GraspmeError

    monkeypatch.setenv("GRASPME_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    calls = []
    monkeypatch.setattr(gen, "generate", lambda req, **kw: calls.append(req))
    p = tmp_path / "preds.json"
    p.write_text(json.dumps(oracle.predict(part_ds, {})))
    with pytest.raises(GraspmeError, match="is not an image of part/val .*nothing was generated"):
        score_file(p, split="part", subset="val", seed=0, log=lambda m: None)
    assert calls == []


def test_the_image_ids_of_an_official_subset_end_at_its_last_scene(tmp_path, monkeypatch):
    """Before generating: image ids 2,000,000 to 2,003,999 are Part's test subset (4,000 scenes);
    one past its last is refused in one line, nothing generated; its last is not refused."""
    import graspme_bench.generate.run as gen
    from graspme_bench.dataset.layout import image_id
    from graspme_bench.errors import GraspmeError

    monkeypatch.setenv("GRASPME_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    calls = []

    class Generated(Exception):
        pass

    def fake_generate(req, **kw):
        calls.append(req)
        raise Generated
    monkeypatch.setattr(gen, "generate", fake_generate)
    rec = {"category_id": 1, "score": 0.5, "bbox": [0, 0, 5, 5]}
    p = tmp_path / "preds.json"
    last = image_id("test", 3999)
    assert last == 2_003_999
    p.write_text(json.dumps([{**rec, "image_id": last + 1}]))
    with pytest.raises(GraspmeError, match=f"image_id {last + 1} is not an image of part/test "
                                           f"\\(2000000..{last}\\); nothing was generated"):
        score_file(p, split="part", subset="test", seed=0, log=lambda m: None)
    assert calls == []
    p.write_text(json.dumps([{**rec, "image_id": last}]))
    with pytest.raises(Generated):  # accepted: the ground truth is then made
        score_file(p, split="part", subset="test", seed=0, log=lambda m: None)
    assert len(calls) == 1 and calls[0].scenes == 4000


def test_an_explicit_seed_0_is_the_seed_scored_whatever_the_file_says(tmp_path, part_ds, monkeypatch):
    """seed=0 given is not 'no seed': the official ground truth asked for is seed 0's, not that
    of the predictions' wrapper; and predictions for another seed than their ground truth's are
    refused in one line (as for another split or subset)."""
    import graspme_bench.generate.run as gen
    from graspme_bench.errors import GraspmeError

    monkeypatch.setenv("GRASPME_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    calls = []

    def fake_generate(req, **kw):
        calls.append(req)
        raise GraspmeError("stop")
    monkeypatch.setattr(gen, "generate", fake_generate)
    p = tmp_path / "preds.json"
    p.write_text(json.dumps({"seed": 3, "predictions": [{"image_id": 2000000, "category_id": 1, "score": 0.5,
                                                          "bbox": [0, 0, 5, 5]}]}))
    with pytest.raises(GraspmeError, match="stop"):
        score_file(p, split="part", subset="test", seed=0, log=lambda m: None)
    assert [c.seed for c in calls] == [0]
    p.write_text(json.dumps({"seed": 3, "predictions": oracle.predict(part_ds, {})}))
    with pytest.raises(GraspmeError, match="the predictions are for seed 3, the ground truth is 0"):
        score_file(p, data=part_ds, log=lambda m: None)


def test_official_data_already_generated_is_used_not_the_cache(tmp_path, part_root, monkeypatch):
    """score --split finds data/<split>/<subset> when it is the complete official subset; a
    folder of another size or seed is not taken for it."""
    import shutil
    from pathlib import Path

    from graspme_bench.score.api import official_data_here
    from graspme_bench.specs.registry import get_split

    root = tmp_path / "data"
    shutil.copytree(part_root, root / "part")
    assert official_data_here("part", "test", 0, root) is None  # 7 scenes at 128 px: not official
    meta = json.loads((root / "part" / "dataset.json").read_text())
    spec = get_split("part")
    meta.update(image_size=spec.image_size, subsets={"test": 4000})
    (root / "part" / "dataset.json").write_text(json.dumps(meta))
    assert official_data_here("part", "test", 0, root) == root / "part" / "test"
    assert official_data_here("part", "test", 1, root) is None
    monkeypatch.chdir(tmp_path)
    from graspme_bench.score.api import resolve_ground_truth

    logs = []
    gt = resolve_ground_truth(None, "test", "part", 0, log=logs.append)
    assert gt.subset_dir == Path("data") / "part" / "test" and "already generated" in logs[0]


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 10), st.sampled_from(["none", "reversible", "cyclic"]))
def test_symmetry_orders_are_the_polygon_symmetries(k, symmetry):
    """The allowed keypoint orders, against their geometric meaning: the orders of a regular
    k-gon's vertices that keep its shape (rotations and reflections, identity among them) for
    `cyclic`; the polyline forwards and backwards for `reversible`; only the order as given for
    `none`. Each a permutation, none twice."""
    from graspme_bench.score.groundtruth import symmetry_permutations

    assume(symmetry != "cyclic" or k >= 3)  # a polygon has 3 corners at least
    perms = symmetry_permutations(symmetry, k)
    assert all(sorted(p) == list(range(k)) for p in perms)
    assert len({tuple(p) for p in perms}) == len(perms)
    assert list(range(k)) in perms
    angles = 2 * np.pi * np.arange(k) / k
    poly = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    if symmetry == "cyclic":
        # an order keeps the polygon when consecutive vertices stay neighbours
        keeps = {tuple(p) for p in itertools.permutations(range(k))
                 if all(np.isclose(np.linalg.norm(poly[p[i]] - poly[p[(i + 1) % k]]),
                                   np.linalg.norm(poly[0] - poly[1])) for i in range(k))} if k <= 7 else None
        want = keeps if keeps is not None else {tuple((s + d * i) % k for i in range(k)) for s in range(k)
                                                for d in (1, -1)}
        assert {tuple(p) for p in perms} == want
    elif symmetry == "reversible":
        assert {tuple(p) for p in perms} == {tuple(range(k)), tuple(range(k - 1, -1, -1))}
    else:
        assert perms == [list(range(k))]


@pytest.mark.parametrize("agnostic", [False, True])
def test_keypoint_evaluations_share_one_preparation_and_agree_with_fresh_ones(part_ds, monkeypatch,
                                                                              agnostic):
    """AP_kp and AP_kp_sym from one set of inputs convert the records to faster-coco-eval's
    native copies once, and give what each gives from inputs of its own."""
    faster = pytest.importorskip("faster_coco_eval")
    from graspme_bench.score import coco
    from graspme_bench.score.groundtruth import load_ground_truth
    from graspme_bench.score.validate import validate_records

    preds = json.loads(json.dumps(_noisy(part_ds, seed=2)))
    gt = load_ground_truth(part_ds)
    recs, _ = validate_records(preds, gt.images, set(gt.categories), gt.num_keypoints)
    calls = []
    real = faster.COCOeval_faster._prepare
    monkeypatch.setattr(faster.COCOeval_faster, "_prepare", lambda self: calls.append(1) or real(self))

    def both(given):
        return (coco.evaluate(gt, recs, "keypoints", agnostic, given=given(), backend="faster"),
                coco.evaluate(gt, recs, "keypoints", agnostic, symmetric=True, given=given(),
                              backend="faster"))

    shared = coco.inputs(gt, recs, "keypoints", agnostic, backend="faster")
    together = both(lambda: shared)
    assert len(calls) == 1
    alone = both(lambda: coco.inputs(gt, recs, "keypoints", agnostic, backend="faster"))
    assert len(calls) == 3
    assert together == alone
    assert 0 < together[0][0] < 100 and together[1][0] >= together[0][0]
