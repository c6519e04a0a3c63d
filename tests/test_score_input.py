"""Untrusted predictions: every defect gets one line naming the record and field, exit 2."""

import json

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import example, given, settings
from hypothesis import strategies as st
from pycocotools import mask as mask_utils

from graspme_bench.cli import cli
from graspme_bench.score.rle import counts_ok


def _good(part_ds):
    coco = json.loads((part_ds / "annotations.json").read_text())
    a = coco["annotations"][0]
    return {"image_id": a["image_id"], "category_id": a["category_id"], "score": 0.9,
            "bbox": a["bbox"], "segmentation": a["segmentation"], "keypoints": a["keypoints"]}


def _run(tmp_path, part_ds, text):
    p = tmp_path / "p.json"
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return CliRunner().invoke(cli, ["score", str(p), "--data", str(part_ds)])


def _edit(rec, **kw):
    r = dict(rec)
    for k, v in kw.items():
        if v is ...:
            r.pop(k)
        else:
            r[k] = v
    return json.dumps([rec, r])  # the defect is in record 1


CASES = [
    ("not json", lambda g: "{this is not json", "not valid JSON"),
    ("nan", lambda g: json.dumps([g]).replace("0.9", "NaN"), "NaN is not a number"),
    ("infinity", lambda g: json.dumps([g]).replace("0.9", "Infinity"), "Infinity is not a number"),
    ("empty file", lambda g: "", "is empty"),
    ("top level", lambda g: '"hello"', "top level must be"),
    ("wrapper field", lambda g: json.dumps({"predictions": [], "model": "x"}), "unknown field 'model'"),
    ("ground-truth file", lambda g: json.dumps({"images": [], "annotations": [g], "categories": []}),
     "this is a COCO ground-truth file"),
    ("wrapper split", lambda g: json.dumps({"predictions": [], "split": "medium", "subset": "test"}),
     "unknown split 'medium'"),
    ("wrapper subset", lambda g: json.dumps({"predictions": [], "split": "part", "subset": "val"}),
     "the predictions are for subset 'val'"),
    ("not an object", lambda g: json.dumps([g, 5]), "prediction 1: must be an object"),
    ("missing field", lambda g: _edit(g, score=...), "prediction 1: missing field 'score'"),
    ("mistyped id", lambda g: _edit(g, image_id="0"), "prediction 1: image_id must be an integer"),
    ("bool id", lambda g: _edit(g, category_id=True), "prediction 1: category_id must be an integer"),
    ("bool image id", lambda g: _edit(g, image_id=True), "prediction 1: image_id must be an integer"),
    ("unknown image", lambda g: _edit(g, image_id=999999), "image_id 999999 is not an image"),
    ("unknown category", lambda g: _edit(g, category_id=77), "unknown category_id 77"),
    ("huge score", lambda g: _edit(g, score=0.5).replace("0.5", "1e400"), "score must be a finite number"),
    ("huge integer", lambda g: _edit(g, bbox=[1, 2, 3, 4]).replace("3, 4]", "3, " + "9" * 400 + "]"),
     "bbox must be 4 finite numbers"),
    ("huge integer score", lambda g: _edit(g, score=7).replace(": 7", ": " + "9" * 400),
     "score must be a finite"),
    ("keypoint length", lambda g: _edit(g, keypoints=[1.0] * 29), "keypoints must be a list of 30"),
    ("keypoint type", lambda g: _edit(g, keypoints=["a"] * 30), "keypoints must be finite"),
    # finite, but beyond the image's bound (metric 1.4): mDist would be infinite
    ("keypoint 1e200", lambda g: _edit(g, keypoints=[1e200, 5.0, 2.0] + g["keypoints"][3:]),
     "prediction 1: keypoints: keypoint 1's x = 1e+200 lies more than 2 image sides outside the image"),
    ("keypoint -1e200", lambda g: _edit(g, keypoints=g["keypoints"][:4] + [-1e200] + g["keypoints"][5:]),
     "prediction 1: keypoints: keypoint 2's y = -1e+200 lies more than"),
    ("keypoint 1e308", lambda g: _edit(g, keypoints=g["keypoints"][:27] + [1e308] + g["keypoints"][28:]),
     "prediction 1: keypoints: keypoint 10's x = 1e+308"),
    ("bbox negative", lambda g: _edit(g, bbox=[1, 2, -3, 4]), "negative width or height"),
    ("bbox short", lambda g: _edit(g, bbox=[1, 2, 3]), "bbox must be 4 finite numbers"),
    ("rle size", lambda g: _edit(g, segmentation={"size": [10, 10], "counts": "P1"}), "is not the image's"),
    ("rle garbage", lambda g: _edit(g, segmentation={**g["segmentation"], "counts": "zzzz~~~"}),
     "RLE counts are malformed"),
    ("rle short", lambda g: _edit(g, segmentation={**g["segmentation"],
                                                   "counts": g["segmentation"]["counts"][:-2]}),
     "RLE counts are malformed"),
    ("polygon", lambda g: _edit(g, segmentation=[[1, 2, 3, 4, 5, 6]]), "polygons are not accepted"),
    ("nothing to score", lambda g: _edit(g, bbox=..., segmentation=..., keypoints=...), "needs at least one"),
    ("duplicate key", lambda g: '[{"image_id": 0, "image_id": 1}]', "duplicate key 'image_id'"),
    ("deep nesting", lambda g: "[" * 100000 + "]" * 100000, "nested too deeply"),
]


@pytest.mark.parametrize("name, make, message", CASES, ids=[c[0] for c in CASES])
def test_defect_gives_one_line(tmp_path, part_ds, name, make, message):
    r = _run(tmp_path, part_ds, make(_good(part_ds)))
    assert r.exit_code == 2, r.output
    assert r.output.startswith("error: ") and r.output.strip().count("\n") == 0, r.output
    if message:
        assert message in r.output, r.output
    assert "Traceback" not in r.output


def test_missing_file(tmp_path, part_ds):
    r = CliRunner().invoke(cli, ["score", str(tmp_path / "nope.json"), "--data", str(part_ds)])
    assert r.exit_code == 2 and "no predictions file" in r.output


def test_size_limit(tmp_path, part_ds):
    p = tmp_path / "big.json"
    p.write_text("[" + " " * (2 * 1024 * 1024) + "]")
    r = CliRunner().invoke(cli, ["score", str(p), "--data", str(part_ds), "--max-size-mb", "1"])
    assert r.exit_code == 2 and "more than the limit" in r.output
    r = CliRunner().invoke(cli, ["score", str(p), "--data", str(part_ds), "--max-size-mb", "4"])
    assert r.exit_code == 0, r.output


@pytest.mark.parametrize("value", [1e200, -1e200, 1e308, -1e308])
def test_a_far_keypoint_is_one_line_and_writes_no_report(tmp_path, part_ds, value):
    """`score --json`: a finite keypoint far beyond the image is refused in one line naming the
    record, exit 2, and no report is written (under metric 1.3 mDist became inf, its std NaN, and
    the JSON writer raised)."""
    g = _good(part_ds)
    bad = {**g, "keypoints": g["keypoints"][:3] + [value] + g["keypoints"][4:]}
    p, out = tmp_path / "p.json", tmp_path / "report.json"
    p.write_text(json.dumps([g, bad]))
    r = CliRunner().invoke(cli, ["score", str(p), "--data", str(part_ds), "--json", str(out)])
    assert r.exit_code == 2 and r.output.strip().count("\n") == 0, r.output
    assert r.output.startswith("error: prediction 1: keypoints: keypoint 2's x = ")
    assert "Traceback" not in r.output
    assert not out.exists()


def test_keypoints_on_the_bound_are_scored_and_beyond_it_refused(tmp_path, part_ds):
    """The bound is [-2 * limit, 3 * limit], limit the image's larger side (128 px here): both
    ends accepted, a hair beyond either refused; every keypoint of the truth lies inside it."""
    g = _good(part_ds)
    limit = 128.0
    cases = ((-2 * limit, True), (3 * limit, True), (-2 * limit - 1e-6, False), (3 * limit + 1e-6, False))
    for x, ok in cases:
        kp = list(g["keypoints"])
        kp[0] = x
        r = _run(tmp_path, part_ds, json.dumps([{**g, "keypoints": kp}]))
        assert (r.exit_code == 0) is ok, (x, r.output)
    truth = np.array([a["keypoints"] for a in json.loads((part_ds / "annotations.json").read_text())
                      ["annotations"]]).reshape(-1, 3)[:, :2]
    assert truth.min() >= -2 * limit and truth.max() <= 3 * limit


@pytest.mark.parametrize("box", [[0, 0, 1e308, 1e308], [1e300, 1e300, 1, 1], [-1e308, -1e308, 1e308, 1e308],
                                 [0, 0, 1e-300, 1e-300]])
def test_every_figure_is_finite_for_hostile_boxes(tmp_path, part_ds, box):
    """Boxes of finite but enormous (or vanishing) size score like any wrong box: every number in
    the report finite, the JSON written."""
    g = _good(part_ds)
    p, out = tmp_path / "p.json", tmp_path / "report.json"
    rec = {k: v for k, v in g.items() if k != "segmentation"}
    p.write_text(json.dumps([g, {**rec, "bbox": box, "score": 0.95}]))
    r = CliRunner().invoke(cli, ["score", str(p), "--data", str(part_ds), "--json", str(out)])
    assert r.exit_code == 0, r.output
    text = out.read_text()
    assert "NaN" not in text and "Infinity" not in text
    rep = json.loads(text)
    assert rep["metrics"]["matched"] > 0 and rep["metrics"]["mDist"] is not None


def _runs(m: np.ndarray) -> list[int]:
    """Uncompressed COCO RLE counts of a mask, written out: run lengths in column-major order,
    the first counting zeros (0 when the mask starts at pixel 0)."""
    flat = m.flatten(order="F")
    runs, cur, n = [], 0, 0
    for v in flat:
        if v != cur:
            runs.append(n)
            cur, n = v, 0
        n += 1
    runs.append(n)
    return runs


def test_a_mask_starting_at_pixel_0_is_accepted_in_every_encoding(tmp_path):
    """An object in the image's corner: its mask's first run of zeros is empty. Its uncompressed
    RLE ([0, ...], as pycocotools' own frPyObjects reads it) and its compressed one (as
    mask.encode writes it) are both accepted, the scorer keeps the very mask pycocotools
    decodes, and each scores as the truth itself (AP_segm 100)."""
    from graspme_bench.score.groundtruth import load_ground_truth
    from graspme_bench.score.validate import validate_records
    from tests.test_score_imperfect import LINE, _ann, _category, _rect, _subset

    corner = _rect(0, 0, 60, 100)
    ds = _subset(tmp_path, [_ann(1, 1, corner, LINE)], [_category(1, "a")])
    runs = _runs(corner)
    assert runs[0] == 0
    py = mask_utils.frPyObjects({"size": [200, 200], "counts": runs}, 200, 200)
    assert (mask_utils.decode(py) == corner).all()  # pycocotools reads it as this mask
    compressed = mask_utils.encode(np.asfortranarray(corner))
    gt = load_ground_truth(ds)
    for n, seg in enumerate(({"size": [200, 200], "counts": runs},
                             {"size": [200, 200], "counts": compressed["counts"].decode()})):
        rec = {"image_id": 0, "category_id": 1, "score": 0.9, "segmentation": seg}
        clean, _ = validate_records([rec], gt.images, set(gt.categories), gt.num_keypoints)
        kept = clean[0]["segmentation"]
        assert (mask_utils.decode({"size": kept["size"], "counts": kept["counts"].encode()}) == corner).all()
        p = tmp_path / "corner.json"
        p.write_text(json.dumps([rec]))
        out = tmp_path / f"r{n}.json"
        r = CliRunner().invoke(cli, ["score", str(p), "--data", str(ds), "--json", str(out)])
        assert r.exit_code == 0, r.output
        assert json.loads(out.read_text())["metrics"]["AP_segm"] == 100.0


def test_uncompressed_rle_is_accepted(tmp_path, part_ds):
    g = _good(part_ds)
    runs = _runs(mask_utils.decode(g["segmentation"]))
    g["segmentation"] = {"size": g["segmentation"]["size"], "counts": [int(x) for x in runs]}
    r = _run(tmp_path, part_ds, json.dumps([g]))
    assert r.exit_code == 0, r.output


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 40), st.integers(1, 40), st.floats(0, 1), st.integers(0, 2**31))
def test_rle_checker_accepts_every_pycocotools_mask(h, w, p, seed):
    m = (np.random.default_rng(seed).random((h, w)) < p).astype(np.uint8)
    counts = mask_utils.encode(np.asfortranarray(m))["counts"]
    assert counts_ok([counts], [h * w]).all()
    assert not counts_ok([counts], [h * w + 1]).any()


def _reference_runs(s: bytes) -> list[int] | None:
    """An independent reading of COCO's compressed counts (pycocotools' rleFrString, written
    out one character at a time): 5 bits per character, 0x20 = more characters follow, 0x10 in
    the last one = negative, runs from the fourth on stored as the difference to the run two
    before. None when the string cannot be read: a character outside the 64 of the alphabet,
    a run left open at the end, or a run of more than 6 characters (pycocotools shifts a
    32-bit int by 5 per character: past 6 its behaviour is undefined)."""
    runs: list[int] = []
    p = 0
    while p < len(s):
        x, k, more = 0, 0, True
        while more:
            if p >= len(s):
                return None
            c = s[p] - 48
            if not 0 <= c < 64:
                return None
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            p += 1
            k += 1
            if not more and c & 0x10:
                x -= 1 << (5 * k)
        if k > 6:
            return None
        if len(runs) > 2:
            x += runs[-2]
        runs.append(x)
    return runs


def _reference_ok(s: bytes, area: int) -> bool:
    runs = _reference_runs(s)
    return bool(runs) and min(runs) >= 0 and sum(runs) == area


def test_reference_reader_reads_pycocotools_counts():
    m = (np.random.default_rng(0).random((30, 20)) < 0.4).astype(np.uint8)
    rle = mask_utils.encode(np.asfortranarray(m))
    runs = _reference_runs(rle["counts"])
    flat = m.flatten(order="F")
    assert sum(runs) == m.size and sum(runs[1::2]) == flat.sum()
    assert flat[: runs[0]].sum() == 0 and flat[runs[0]: runs[0] + runs[1]].all()


def _perturbed(data: bytes, area_delta: int, seed: int) -> tuple[bytes, int]:
    """A real mask's counts with one character changed or dropped (often still well formed,
    with runs that no longer add up), against an area off by area_delta."""
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(1, 30)), int(rng.integers(1, 30))
    m = (rng.random((h, w)) < rng.random()).astype(np.uint8)
    s = bytearray(mask_utils.encode(np.asfortranarray(m))["counts"])
    if data and s:
        i = data[0] % len(s)
        if len(data) > 1 and data[1] % 3 == 0:
            del s[i]
        else:
            s[i] = 48 + data[-1] % 64
    return bytes(s), max(h * w + area_delta, 1)


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=0, max_size=40), st.integers(1, 2000))
def test_rle_checker_agrees_with_a_reference_reader_on_random_strings(data, area):
    s = bytes(48 + (b % 64) for b in data)
    assert counts_ok([s], [area])[0] == _reference_ok(s, area), s


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=0, max_size=3), st.integers(-3, 3), st.integers(0, 2**31))
def test_rle_checker_agrees_with_a_reference_reader_on_damaged_masks(data, delta, seed):
    s, area = _perturbed(data, delta, seed)
    assert counts_ok([s], [area])[0] == _reference_ok(s, area), (s, area)


def test_rle_checker_batches_agree_with_the_reference():
    """Many masks in one call (the vectorised path mixes their characters): each verdict is
    still its own."""
    cases = [_perturbed(bytes([i % 251, i % 5, i % 256]) if i % 2 else b"", i % 3 - 1 if i % 2 else 0, i)
             for i in range(500)]  # every other one intact
    ok = counts_ok([s for s, _ in cases], [a for _, a in cases])
    ref = np.array([_reference_ok(s, a) for s, a in cases])
    assert 50 < ref.sum() < 450  # both verdicts well represented
    assert (ok == ref).all()


def _encode_runs(runs: list[int]) -> bytes:
    """COCO's compressed counts of `runs` (pycocotools' rleToString, written out in Python):
    from the 4th run on the difference to the run two before, 5 bits a character with a
    continuation bit, the last character's 0x10 bit the sign."""
    out = bytearray()
    for i, r in enumerate(runs):
        x = r - runs[i - 2] if i > 2 else r
        more = True
        while more:
            c = x & 0x1F
            x >>= 5  # arithmetic: a negative value ends at -1
            more = x != -1 if c & 0x10 else x != 0
            out.append(48 + (c | (0x20 if more else 0)))
    return bytes(out)


def test_the_runs_encoder_is_pycocotools():
    rng = np.random.default_rng(1)
    for _ in range(50):
        m = (rng.random((int(rng.integers(1, 40)), int(rng.integers(1, 40)))) < rng.random()).astype(np.uint8)
        rle = mask_utils.encode(np.asfortranarray(m))
        runs = _reference_runs(rle["counts"])
        assert _encode_runs(runs) == rle["counts"]


@settings(max_examples=400, deadline=None)
@given(st.lists(st.integers(-40, 300), min_size=1, max_size=12), st.integers(-1, 1))
@example([5, -1, 3], 0)  # a run of -1 that the others make up for: the total is right
@example([2, 3, 4, -1, 9], 0)  # the same past the third run, where runs are stored as deltas
@example([0, 4, 0, 2], 0)  # empty runs are allowed
def test_rle_checker_refuses_negative_runs_and_wrong_totals(runs, off):
    """Any runs, encoded as pycocotools would: valid exactly when no run is negative and they
    add up to the area (an independent statement of the rule, not the reader's)."""
    area = max(sum(runs) + off, 1)
    want = all(r >= 0 for r in runs) and sum(runs) == area
    assert counts_ok([_encode_runs(runs)], [area])[0] == want, (runs, area)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**31), st.integers(0, 255), st.integers(0, 10**6))
def test_rle_checker_refuses_any_character_outside_the_alphabet(seed, byte, where):
    """A real mask's counts with one character replaced by any byte: a byte outside COCO's 64
    characters ('0' to 'o') makes it unreadable, whatever the runs would add up to."""
    rng = np.random.default_rng(seed)
    m = (rng.random((int(rng.integers(1, 20)), int(rng.integers(1, 20)))) < 0.5).astype(np.uint8)
    s = bytearray(mask_utils.encode(np.asfortranarray(m))["counts"])
    s[where % len(s)] = byte
    ok = counts_ok([bytes(s)], [m.size])[0]
    if not 48 <= byte <= 111:
        assert not ok
    assert ok == _reference_ok(bytes(s), m.size)


def test_predictions_of_another_subset_are_refused_not_scored_zero(tmp_path, part_ds):
    """Perfect predictions made on val and scored against test: 1.2 numbered every subset's
    images from 0, so they scored AP 0 and exit 0; now image ids differ between subsets and the
    file fails in one line."""
    from graspme_bench.generate import Request, generate

    out = tmp_path / "part"
    generate(Request(split="part", seed=0, subsets=("val",), scenes=2, workers=1, out=out, image_size=64),
             progress=False, log=lambda m: None)
    preds = tmp_path / "val-preds.json"
    r = CliRunner().invoke(cli, ["baseline", "run", "oracle", "--data", str(out / "val"), "-o", str(preds)])
    assert r.exit_code == 0, r.output
    first = json.loads(preds.read_text())[0]["image_id"]
    assert first >= 1_000_000  # val's ids
    r = CliRunner().invoke(cli, ["score", str(preds), "--data", str(part_ds)])
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert f"image_id {first} is not an image of this subset" in r.output
    test_ids = {im["id"] for im in json.loads((part_ds / "annotations.json").read_text())["images"]}
    val_ids = {p["image_id"] for p in json.loads(preds.read_text())}
    assert min(test_ids) == 2_000_000 and not test_ids & val_ids


@pytest.mark.parametrize("was_on", [True, False])
@pytest.mark.parametrize("fails", [False, True])
def test_scoring_runs_without_the_cycle_collector_and_restores_it(tmp_path, part_ds, monkeypatch,
                                                                 was_on, fails):
    """The cycle collector is off while a file is parsed and scored (half of parsing time,
    CHANGELOG.md, "Earlier measurements": metric 1.2, where the rest went), and the caller's
    setting is back afterwards, an error or not."""
    import gc

    from graspme_bench.errors import GraspmeError
    from graspme_bench.score import api

    seen = []
    real = api.score

    def spy(*a, **k):
        seen.append(gc.isenabled())
        if fails:
            raise GraspmeError("boom")
        return real(*a, **k)

    monkeypatch.setattr(api, "score", spy)
    p = tmp_path / "p.json"
    p.write_text(json.dumps([_good(part_ds)]))
    (gc.enable if was_on else gc.disable)()
    try:
        for call in (lambda: api.score_file(p, data=part_ds),
                     lambda: api.score_records([_good(part_ds)], data=part_ds)):
            if fails:
                with pytest.raises(GraspmeError):
                    call()
            else:
                assert call()["metrics"]["AP_kp"] is not None
            assert gc.isenabled() is was_on
    finally:
        gc.enable()
    assert seen == [False, False]


def test_predictions_of_another_split_get_a_warning(tmp_path, part_ds, simple_ds):
    """Simple's test predictions whose image ids and categories fit Part's test subset score 0,
    with a warning that names the likely cause; a file that matches anything gets none."""
    from graspme_bench.baselines import registry
    from graspme_bench.score.api import score_file

    part = json.loads((part_ds / "annotations.json").read_bytes())
    ids, cats = {im["id"] for im in part["images"]}, {c["id"] for c in part["categories"]}
    k = len(part["categories"][0]["keypoints"])
    other = [{**r, "keypoints": (r["keypoints"] + [0.0] * 3 * k)[:3 * k]}
             for r in registry.run("oracle", simple_ds) if r["image_id"] in ids and r["category_id"] in cats]
    assert other
    p = tmp_path / "simple-on-part.json"
    p.write_text(json.dumps(other))
    rep = score_file(p, data=part_ds, log=lambda m: None)
    assert rep["predictions"]["matched_pairs"] == 0 and rep["ranking"]["AP_manifold_class_agnostic"] == 0
    assert any("predictions made on another split or subset" in w for w in rep["warnings"]), rep["warnings"]
    p.write_text(json.dumps(registry.run("oracle", part_ds)))
    rep = score_file(p, data=part_ds, log=lambda m: None)
    assert not any("another split" in w for w in rep["warnings"])
