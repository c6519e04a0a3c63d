"""Pure pieces of the grasp track, against computations of their own.

Which object a planner's grasp is of (grasp/evaluate.py `_object_at`): the object under its
centre pixel, else the one whose nearest pixel centre lies within the radius (ties: the lower
instance id). Its search window is a fast path; here it must agree with a brute-force search
over the whole image, at distances exactly on the radius and at the image's edges."""

import math
import re
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from graspme_bench.grasp.evaluate import _object_at
from graspme_bench.grasp.geometry import depth_at


def _brute(seg, u, v, radius, by_instance):
    h, w = seg.shape
    c, r = math.floor(u), math.floor(v)
    if 0 <= c < w and 0 <= r < h and int(seg[r, c]) in by_instance:
        return by_instance[int(seg[r, c])]
    best = None
    for y in range(h):
        for x in range(w):
            i = int(seg[y, x])
            if i in by_instance:
                d2 = (x + 0.5 - u) ** 2 + (y + 0.5 - v) ** 2
                if d2 <= radius ** 2 and (best is None or (d2, i) < best[:2]):
                    best = (d2, i)
    return None if best is None else by_instance[best[1]]


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(-3, 15, allow_nan=False), st.floats(-3, 15, allow_nan=False),
       st.sampled_from([0.0, 0.5, 1.0, 2.0, 2.5, 3.0, 4.2]))
def test_the_window_finds_what_the_whole_image_finds(seed, u, v, radius):
    rng = np.random.default_rng(seed)
    seg = np.where(rng.random((12, 12)) < 0.06, rng.integers(1, 4, (12, 12)), 0)
    by_instance = {1: "a", 2: "b", 3: "c"}
    assert _object_at(seg, u, v, radius, by_instance) == _brute(seg, u, v, radius, by_instance)


def test_a_pixel_exactly_on_the_radius_is_found_in_each_direction():
    for dy, dx in ((3, 0), (-3, 0), (0, 3), (0, -3)):
        seg = np.zeros((21, 21), int)
        seg[10 + dy, 10 + dx] = 7
        assert _object_at(seg, 10.5, 10.5, 3.0, {7: "obj"}) == "obj", (dy, dx)
        assert _object_at(seg, 10.5, 10.5, 2.999, {7: "obj"}) is None


def test_depth_at_reads_the_pixel_that_contains_the_point():
    """COCO's continuous coordinates: pixel (c, r) covers [c, c + 1) x [r, r + 1); outside the
    image the nearest border pixel."""
    h, w = 6, 8
    depth = np.arange(h * w, dtype=float).reshape(h, w)  # each pixel's value names it
    uv = np.array([[2.7, 3.6], [0.0, 0.0], [7.999, 5.999], [3.5, 1.5], [-4.0, 2.2], [9.5, 7.0], [4.49, 0.51]])
    want = [depth[int(math.floor(v)), int(math.floor(u))] if 0 <= u < w and 0 <= v < h
            else depth[min(max(int(math.floor(v)), 0), h - 1), min(max(int(math.floor(u)), 0), w - 1)]
            for u, v in uv]
    assert depth_at(depth, uv).tolist() == want == [26.0, 0.0, 47.0, 11.0, 16.0, 47.0, 4.0]


def _rect(**kw):
    return {"image_id": 2000000, "center": [10.0, 12.0], "angle": 30.0, "opening": 20.0, "jaw": 8.0,
            "score": 0.9, **kw}


def test_a_planners_booleans_are_not_numbers_even_where_they_equal_one():
    """true == 1 and false == 0 in Python: a grasp whose numbers or image id are booleans is
    refused, naming the field, in one line; the same grasp with the numbers is taken."""
    import pytest

    from graspme_bench.errors import GraspmeError
    from graspme_bench.grasp.planner_grasps import read_grasps

    images = {2000000: {"id": 2000000, "width": 64, "height": 64}, 0: {"id": 0, "width": 64, "height": 64},
              1: {"id": 1, "width": 64, "height": 64}}
    kind, ok = read_grasps({"format": "rectangles", "grasps": [_rect(opening=1, score=1, angle=0)]}, images,
                           Path("x"), 0.085)
    assert kind == "rectangles" and len(ok) == 1
    for field, value, says in (("opening", True, "opening must be a finite number"),
                               ("score", True, "score must be a finite number"),
                               ("angle", False, "angle must be a finite number"),
                               ("center", [True, 3.0], "center must be [x, y]"),
                               ("image_id", True, "image_id True is not an image"),
                               ("image_id", False, "image_id False is not an image")):
        with pytest.raises(GraspmeError, match=f"grasp 0: {re.escape(says)}"):
            read_grasps({"format": "rectangles", "grasps": [_rect(**{field: value})]}, images, Path("x"),
                        0.085)
