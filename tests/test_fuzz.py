"""Property-based hostile input: every predictions file ends in a report or a documented
one-line error (never a traceback or a hang); every malformed definition in a DefinitionError."""

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from graspme_bench.errors import DefinitionError, GraspmeError
from graspme_bench.score.api import score_file
from graspme_bench.specs import load_object_def, load_split_spec
from tests.helpers import STICK_DEF

weird_numbers = st.one_of(
    st.integers(-10**30, 10**30), st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([-0.0, 1e308, -1e308, 5e-324, 0, 1, 2, 1e9]))
weird_scalars = st.one_of(weird_numbers, st.booleans(), st.none(), st.text(max_size=8),
                          st.sampled_from(["", "ü", "😀", "0", "NaN"]))
anything = st.recursive(
    weird_scalars,
    lambda c: st.one_of(st.lists(c, max_size=5), st.dictionaries(st.text(max_size=5), c, max_size=4)),
    max_leaves=20)


@st.composite
def records(draw, images, cats, k):
    r = {}
    fields = {
        "image_id": st.one_of(st.sampled_from(images), weird_scalars),
        "category_id": st.one_of(st.sampled_from(cats), weird_scalars),
        "score": st.one_of(st.floats(0, 1), weird_scalars),
        "bbox": st.one_of(st.lists(weird_numbers, min_size=4, max_size=4), anything),
        "keypoints": st.one_of(st.lists(st.floats(-600, 600), min_size=3 * k, max_size=3 * k),
                               st.lists(weird_numbers, max_size=3 * k + 3), anything),
        "segmentation": st.one_of(
            st.fixed_dictionaries({"size": st.just([128, 128]), "counts": st.text(max_size=12)}),
            st.fixed_dictionaries({
                "size": st.lists(st.integers(-5, 300), max_size=3),
                "counts": st.one_of(st.lists(st.integers(-3, 20000), max_size=4), anything)}),
            anything),
    }
    for key, strat in fields.items():
        if draw(st.floats(0, 1)) < 0.8:
            r[key] = draw(strat)
    if draw(st.booleans()):
        r[draw(st.text(max_size=6))] = draw(anything)
    return r


@pytest.fixture(scope="module")
def gt_ids(part_ds):
    coco = json.loads((part_ds / "annotations.json").read_text())
    return [im["id"] for im in coco["images"]], [c["id"] for c in coco["categories"]]


@settings(max_examples=1000, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_hostile_predictions_end_in_a_report_or_a_documented_error(tmp_path_factory, part_ds, gt_ids, data):
    images, cats = gt_ids
    top = data.draw(st.sampled_from(["list", "wrapper", "junk"]))
    recs = data.draw(st.lists(records(images, cats, 10), max_size=6))
    if top == "list":
        doc = recs
    elif top == "wrapper":
        doc = {"predictions": recs, **data.draw(st.dictionaries(
            st.sampled_from(["split", "subset", "seed", "extra"]), weird_scalars, max_size=2))}
    else:
        doc = data.draw(anything)
    text = json.dumps(doc, ensure_ascii=data.draw(st.booleans()))
    if data.draw(st.floats(0, 1)) < 0.1:  # raw damage: cut the text somewhere
        text = text[: data.draw(st.integers(0, len(text)))]
    p = tmp_path_factory.mktemp("fuzz") / "p.json"
    p.write_text(text)
    try:
        rep = score_file(p, data=part_ds, log=lambda m: None)
    except GraspmeError as e:
        msg = str(e)
        assert msg and "\n" not in msg and "Traceback" not in msg
        return
    m = rep["metrics"]
    for k in ("AP_bb", "AP_segm", "AP_kp", "AP_kp_sym"):
        assert m[k] is None or 0 <= m[k] <= 100
    assert m["mDist"] is None or np.isfinite(m["mDist"])


GOOD = STICK_DEF


@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
@given(cut=st.integers(0, len(GOOD)), insert=st.text(max_size=12), drop=st.integers(0, 40))
def test_fuzzed_definitions_load_or_name_the_field(tmp_path_factory, cut, insert, drop):
    text = GOOD[:cut] + insert + GOOD[cut + drop:]
    p = tmp_path_factory.mktemp("defs") / "stick.toml"
    p.write_text(text)
    try:
        d = load_object_def(p)
    except DefinitionError as e:
        assert str(p) in str(e) and "\n" not in str(e)
        return
    from graspme_bench.objects.instance import sample_instance

    try:
        sample_instance(d, np.random.default_rng(0))
    except DefinitionError as e:
        assert str(p) in str(e)


@settings(max_examples=200, deadline=None, suppress_health_check=list(HealthCheck))
@given(line=st.integers(0, 40), value=st.one_of(st.text(max_size=6).map(json.dumps), st.integers().map(str),
                                                 st.sampled_from(["[]", "[1, 0]", "true", "{}", "-1"])))
def test_fuzzed_split_specs_load_or_name_the_field(tmp_path_factory, line, value):
    from graspme_bench.resources import data_dir

    lines = (data_dir("splits") / "part.toml").read_text().splitlines()
    assignments = [i for i, s in enumerate(lines) if "=" in s and not s.startswith("#")]
    i = assignments[line % len(assignments)]
    key = lines[i].split("=")[0]
    lines[i] = f"{key}= {value}"
    p = tmp_path_factory.mktemp("splits") / "part.toml"
    p.write_text("\n".join(lines))
    try:
        load_split_spec(p)
    except DefinitionError as e:
        assert str(p) in str(e) and "\n" not in str(e)
