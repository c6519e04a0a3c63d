"""Metric 1.4's property, tried by an adversary: a record's object depends on that record and the
ground truth alone, so adding a record can raise AP_manifold only by becoming the candidate of
the object it overlaps most, and then by no more than putting it in the old candidate's place.

The scenes are made here: objects in a row, each partly hidden behind the next, so that their
boxes overlap their neighbours' (as on the Part test image where metric 1.3's greedy matching
let a record written twice raise the figure). Which object a record overlaps most, and which
record an object's best-scored is, are computed here from the pixels and boxes, not by the
scorer."""

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pycocotools import mask as mask_utils

from graspme_bench.score.api import score_records
from tests.test_score_imperfect import K, _ann, _category, _rect, _rle, _subset

SIZE = 200


def _kp(points) -> list[float]:
    full = np.zeros((K, 3))
    full[: len(points), :2], full[: len(points), 2] = points, 2
    return full.reshape(-1).tolist()


def _ap(preds, ds, agnostic) -> float:
    return score_records(preds, data=ds, class_agnostic=agnostic)["metrics"]["AP_manifold"]


# -- the constructed case ----------------------------------------------------------------------

def _two_touching(tmp_path):
    """X in front, Y behind it (an L of which X hides the corner): Y's box overlaps X's."""
    x_mask = _rect(20, 20, 80, 100)
    y_mask = _rect(80, 20, 100, 110) | _rect(40, 100, 80, 110)
    lx = [(50, 30), (50, 50), (50, 70), (50, 90)]
    ly = [(90, 30), (90, 50), (90, 70), (90, 90)]
    ax, ay = _ann(1, 1, x_mask, lx), _ann(2, 1, y_mask, ly)
    assert ax["bbox"] == [20, 20, 60, 80] and ay["bbox"] == [40, 20, 60, 90]
    return _subset(tmp_path, [ax, ay], [_category(1, "a")]), lx, ly


def test_a_record_written_twice_scores_as_written_once(tmp_path):
    """A box-only record carrying Y's keypoints whose box overlaps X (IoU 0.81) a little more than
    Y (0.60). It is X's and fails there: AP_manifold 0. Under metric 1.3 the same record written
    twice scored 25.2: the second copy, X taken, took Y and passed. Now the copy is X's too, a
    second record of X: a false positive. Junk keypoints in the same box above it, too."""
    ds, lx, ly = _two_touching(tmp_path)
    r = {"image_id": 0, "category_id": 1, "score": 0.9, "bbox": [20, 20, 70, 85], "keypoints": _kp(ly)}
    junk = {**r, "keypoints": _kp([(5, 5), (6, 150), (190, 8), (100, 199)])}
    for agnostic in (False, True):
        once = score_records([r], data=ds, class_agnostic=agnostic)
        assert once["metrics"]["AP_manifold"] == 0.0 and once["metrics"]["matched"] == 50.0
        for more in ([r, dict(r)], [r, {**junk, "score": 0.9}], [r, {**junk, "score": 0.95}],
                     [{**r, "score": 0.5}, junk]):
            twice = score_records(more, data=ds, class_agnostic=agnostic)
            assert twice["metrics"]["AP_manifold"] == 0.0, more
            assert twice["ranking"]["AP_manifold_class_agnostic"] == 0.0
            assert twice["ranking"]["AP_manifold_per_class"] == 0.0
            assert twice["metrics"]["matched"] == 50.0  # Y is found by nothing
    # the record that does overlap Y most finds it, as it should: below the first in the
    # canonical order (equal scores, by content), one of two objects at precision 1/2, read at
    # the 51 recall points 0..0.5 of 101
    right = {**r, "bbox": [40, 20, 60, 90]}
    assert _ap([r, right], ds, True) == pytest.approx(100 * 0.5 * 51 / 101, abs=1e-3)


# -- the property ------------------------------------------------------------------------------

def _scene(rng):
    """3-5 objects in a row, each hidden in part by the next (drawn in front of it): visible
    masks that do not overlap, boxes that do. Each gets a vertical line of 4 keypoints through
    its visible part, and one of two categories."""
    n = int(rng.integers(3, 6))
    full = []
    for j in range(n):
        x0 = 15 + 30 * j + int(rng.integers(-4, 5))
        y0 = int(rng.integers(20, 50))
        full.append(_rect(x0, y0, x0 + int(rng.integers(45, 60)), y0 + int(rng.integers(60, 110)), SIZE))
    anns = []
    for j in range(n):
        visible = full[j].astype(bool)
        for front in full[j + 1:]:
            visible &= ~front.astype(bool)
        ys, xs = np.nonzero(visible)
        cx = float(np.median(xs))
        top, bottom = float(ys.min()) + 3, float(ys.max()) - 3
        line = [(cx, top + (bottom - top) * t) for t in (0, 1 / 3, 2 / 3, 1)]
        anns.append(_ann(j + 1, int(rng.integers(1, 3)), visible.astype(np.uint8), line))
    return anns


def _jitter(points, rng, scale):
    return (np.asarray(points, float) + rng.normal(0, scale, (len(points), 2))).clip(1, SIZE - 1)


def _shifted_mask(ann, rng):
    m = mask_utils.decode(ann["segmentation"])
    return np.roll(m, (int(rng.integers(-3, 4)), int(rng.integers(-3, 4))), axis=(0, 1))


SCORES = (0.3, 0.5, 0.9)  # drawn often, so that ties are common


def _score_value(rng):
    return float(rng.choice(SCORES)) if rng.random() < 0.5 else float(rng.uniform(0.05, 1.0))


def _imperfect(anns, rng):
    """Each object found with probability 0.85, by a record with a mask (its own, moved), a box
    (its own, jittered) or both; keypoints moved 0-5 px; the wrong category one time in five."""
    preds = []
    for a in anns:
        if rng.random() > 0.85:
            continue
        kg = np.asarray(a["keypoints"], float).reshape(-1, 3)[:4, :2]
        rec = {"image_id": 0, "category_id": a["category_id"] if rng.random() > 0.2 else 3 - a["category_id"],
               "score": _score_value(rng), "keypoints": _kp(_jitter(kg, rng, rng.uniform(0, 5)))}
        kind = rng.choice(["mask", "box", "both"])
        if kind in ("mask", "both"):
            rec["segmentation"] = _rle(_shifted_mask(a, rng))
        if kind in ("box", "both"):
            x, y, w, h = a["bbox"]
            rec["bbox"] = [float(v) for v in np.asarray([x, y, w, h]) + rng.normal(0, 2, 4).clip(-3, 3)]
        preds.append(rec)
    return preds


def _addition(anns, preds, rng, kind, t=(0.0, 1.0), own=None):
    """One record a submitter might add: `neighbour` a box-only record over two touching objects
    carrying one's keypoints; `duplicate` an existing record again (its keypoints moved, or
    exactly); `box` / `mask` / `keypoints` a record with that field alone; `junk` a 1 x 1 px box.
    Its score: one already there (a tie), above all, below all, or any."""
    where = rng.integers(len(anns) - 1)
    a, b = anns[where], anns[where + 1]
    kb = np.asarray(b["keypoints"], float).reshape(-1, 3)[:4, :2]
    ka = np.asarray(a["keypoints"], float).reshape(-1, 3)[:4, :2]
    if kind == "neighbour":
        x0, y0 = min(a["bbox"][0], b["bbox"][0]), min(a["bbox"][1], b["bbox"][1])
        x1 = max(a["bbox"][0] + a["bbox"][2], b["bbox"][0] + b["bbox"][2])
        y1 = max(a["bbox"][1] + a["bbox"][3], b["bbox"][1] + b["bbox"][3])
        t = rng.uniform(*t)  # between the one's box and the union of both
        box = np.asarray(a["bbox"], float) * (1 - t) + np.asarray([x0, y0, x1 - x0, y1 - y0]) * t
        theirs = (rng.random() < 0.7) if own is None else not own  # the neighbour's keypoints
        rec = {"bbox": box.tolist(), "keypoints": _kp(_jitter(kb if theirs else ka, rng, 1))}
    elif kind == "duplicate" and preds:
        rec = dict(preds[int(rng.integers(len(preds)))])
        if rng.random() < 0.5 and "keypoints" in rec:
            kp = np.asarray(rec["keypoints"], float).reshape(-1, 3)[:4, :2]
            rec["keypoints"] = _kp(_jitter(kp, rng, rng.uniform(0.3, 4)))
    elif kind == "box":
        rec = {"bbox": [float(v) for v in a["bbox"]]}
    elif kind == "mask":
        rec = {"segmentation": _rle(_shifted_mask(a, rng))}
    elif kind == "keypoints":
        rec = {"keypoints": _kp(_jitter(ka, rng, rng.uniform(0, 3)))}
    else:  # junk
        x, y = (float(v) for v in rng.uniform(0, SIZE - 2, 2))
        rec = {"bbox": [x, y, 1.0, 1.0], "keypoints": _kp(_jitter(ka, rng, 1))}
    rec = {k: v for k, v in rec.items() if k in ("bbox", "segmentation", "keypoints")}
    have = [p["score"] for p in preds] or [0.5]
    mode = rng.choice(["tie", "top", "bottom", "any"])
    score = {"tie": float(rng.choice(have)), "top": max(have) + 0.05, "bottom": min(have) / 2,
             "any": float(rng.uniform(0, 1.2))}[mode]
    cid = int(rng.integers(1, 3)) if rng.random() < 0.5 else a["category_id"]
    return {"image_id": 0, "category_id": cid, "score": score, **rec}


def _box_iou(p, q):
    ix = max(0.0, min(p[0] + p[2], q[0] + q[2]) - max(p[0], q[0]))
    iy = max(0.0, min(p[1] + p[3], q[1] + q[3]) - max(p[1], q[1]))
    union = p[2] * p[3] + q[2] * q[3] - ix * iy
    return ix * iy / union if union > 0 else 0.0


def _oks(rec, a):
    kg = np.asarray(a["keypoints"], float).reshape(-1, 3)
    kp = np.asarray(rec["keypoints"], float).reshape(-1, 3)
    vis = kg[:, 2] > 0
    e = ((kp[:, :2] - kg[:, :2]) ** 2).sum(1) / (2 * 0.05) ** 2 / (a["area"] + np.spacing(1)) / 2
    return float(np.exp(-e[vis]).mean())


def _object_of(rec, anns, agnostic):
    """Written from docs/METRICS.md: the object (its index) whose mask the record's mask overlaps
    most (pixels counted), else whose box its box does, else by OKS; same category unless
    class-agnostic; the first on a tie; None below 0.5."""
    best, arg = -1.0, None
    for j, a in enumerate(anns):
        if not agnostic and a["category_id"] != rec["category_id"]:
            continue
        if "segmentation" in rec:
            pm = mask_utils.decode(rec["segmentation"]).astype(bool)
            gm = mask_utils.decode(a["segmentation"]).astype(bool)
            v = (pm & gm).sum() / (pm | gm).sum() if (pm | gm).any() else 0.0
        elif "bbox" in rec:
            v = _box_iou(rec["bbox"], a["bbox"])
        else:
            v = _oks(rec, a)
        if v > best:
            best, arg = v, j
    return arg if best >= 0.5 else None


@settings(max_examples=100, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1),
       kind=st.sampled_from(["neighbour", "duplicate", "copy of the sloppy one", "box", "mask", "keypoints",
                             "junk"]))
def test_adding_a_record_raises_ap_manifold_only_as_its_objects_new_candidate(tmp_path_factory, seed, kind):
    """For imperfect predictions of touching objects (masks, boxes or both; ties; wrong
    categories; half the time a box-only record over two neighbours carrying one's keypoints, the
    audit's case) and one added record R of any kind at any score, per class and class-agnostic
    (the examples fixed, derandomized, so that the planted 1.3 matching fails it every run):
    - R of no object, or below its object's best-scored record C: AP_manifold does not rise;
    - R above C (it becomes the candidate): AP_manifold is at most that of the predictions with
      R in C's place (C, now a second record of its object, can only cost precision); an equal
      score is either case, so the larger of the two bounds holds;
    - R of an object no record was of: a new find, free to raise it;
    - R without keypoints (no manifold): never a rise."""
    rng = np.random.default_rng(seed)
    anns = _scene(rng)
    ds = _subset(tmp_path_factory.mktemp("row"), anns,
                 [_category(1, "a"), _category(2, "b")])
    preds = _imperfect(anns, rng)
    sloppy = None
    if kind == "copy of the sloppy one" or rng.random() < 0.5:
        # a sloppy record already there (the audit's case): a box between one object's and the
        # union with its neighbour's, carrying the neighbour's keypoints
        sloppy = _addition(anns, preds, rng, "neighbour", t=(0.6, 1.0), own=False)
        preds.append(sloppy)
    preds = json.loads(json.dumps(preds))
    if kind == "copy of the sloppy one":  # written again, at its score or above
        r = {**sloppy, "score": sloppy["score"] + float(rng.choice([0.0, 0.05]))}
    else:
        r = _addition(anns, preds, rng, kind)
    r = json.loads(json.dumps(r))
    _assert_no_false_rise(preds, r, anns, ds)


def _assert_no_false_rise(preds, r, anns, ds):
    """The property, per class and class-agnostic (its cases in the test below's docstring)."""
    for agnostic in (False, True):
        base, after = _ap(preds, ds, agnostic), _ap(preds + [r], ds, agnostic)
        j = _object_of(r, anns, agnostic)
        mine = [p for p in preds if j is not None and _object_of(p, anns, agnostic) == j]
        best = max(mine, key=lambda p: p["score"]) if mine else None
        if "keypoints" not in r or j is None or (best is not None and r["score"] < best["score"]):
            assert after <= base + 1e-9, (agnostic, base, after)
        elif best is not None:
            swapped = [p for p in preds if p is not best] + [r]
            bound = _ap(swapped, ds, agnostic)
            if r["score"] == best["score"]:
                bound = max(bound, base)
            assert after <= bound + 1e-9, (agnostic, base, after, bound)


SLOPPY_SEEDS = range(60)


@pytest.mark.parametrize("seed", SLOPPY_SEEDS[::10])
def test_a_sloppy_record_written_again_never_raises_the_headline(tmp_path, seed):
    """The audit's case in every scene of fixed seeds: a box-only record between one object's box
    and the union with its touching neighbour's, carrying the neighbour's keypoints, written
    again at its score or above. The property holds for each; the planted 1.3 matching breaks it
    in 6 of these 60 scenes (seeds 23, 26, 32, 34, 39 and 54; tools/mutation_check.py)."""
    for s in SLOPPY_SEEDS[seed:seed + 10]:
        rng = np.random.default_rng(s)
        anns = _scene(rng)
        ds = _subset(tmp_path / f"s{s}", anns, [_category(1, "a"), _category(2, "b")])
        preds = _imperfect(anns, rng)
        sloppy = _addition(anns, preds, rng, "neighbour", t=(0.6, 1.0), own=False)
        preds = json.loads(json.dumps(preds + [sloppy]))
        r = {**sloppy, "score": sloppy["score"] + float(rng.choice([0.0, 0.05]))}
        _assert_no_false_rise(preds, r, anns, ds)


# -- class-agnostic figures ignore the labels ---------------------------------------------------

@pytest.mark.parametrize("cap", [False, True])
def test_relabelled_predictions_score_the_same_class_agnostic(part_ds, cap):
    """Every class-agnostic figure (metrics, per category, operating point, the ranked
    AP_manifold) is the same when the predictions' categories are all 1, or mapped c -> 9 - c,
    or drawn at random: with many equal scores (the canonical order must not read the label) and,
    with `cap`, over 100 records on an image (which 100 are kept must not read it either)."""
    from graspme_bench.score.groundtruth import load_ground_truth
    from tests.test_score_imperfect import _additions
    from tests.test_score_imperfect import _imperfect as imperfect_of_gt

    gt = load_ground_truth(part_ds)
    rng = np.random.default_rng(8)
    preds = [{**p, "score": float(rng.choice([0.25, 0.5]))} for p in imperfect_of_gt(gt, rng)]
    preds += _additions(gt, preds, rng, "duplicate")
    # the same records, another label
    preds += [{**p, "category_id": int(rng.choice(sorted(gt.categories)))} for p in preds[::3]]
    if cap:
        image = preds[0]["image_id"]
        mine = [p for p in preds if p["image_id"] == image]
        preds += [{**mine[n % len(mine)], "category_id": int(rng.choice(sorted(gt.categories))),
                   "score": 0.5} for n in range(110)]
    cats = sorted(gt.categories)
    relabel = [lambda c: cats[0], lambda c: cats[-1 - cats.index(c)],
               lambda c: int(np.random.default_rng(c).choice(cats))]
    first = score_records(preds, data=part_ds, class_agnostic=True)
    assert bool(first["warnings"]) is cap
    for f in relabel:
        again = score_records([{**p, "category_id": f(p["category_id"])} for p in preds], data=part_ds,
                              class_agnostic=True)
        for key in ("metrics", "per_category", "operating_point", "boxes", "notes", "warnings"):
            assert again[key] == first[key], key
        key = "AP_manifold_class_agnostic"
        assert again["ranking"][key] == first["ranking"][key]
