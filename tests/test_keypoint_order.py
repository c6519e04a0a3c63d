"""The keypoint orders of reversible types on padded keypoints (issue 45): a type with k < K real
keypoints carries K - k padding rows (v = 0) after them; an order is read from the k real ones
and moves only them, whatever the padding holds."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from graspme_bench.keypoint_order import canonical, labelled

coord = st.floats(-50, 600, allow_nan=False)


@st.composite
def padded(draw):
    k = draw(st.integers(2, 5))
    pad = draw(st.integers(1, 8))
    real = np.array([[draw(coord), draw(coord), draw(st.sampled_from([1, 2]))] for _ in range(k)], float)
    padding = np.array([[draw(coord), draw(coord), 0] for _ in range(pad)], float)
    return real, padding


@settings(max_examples=200, deadline=None)
@given(padded())
def test_an_order_moves_only_the_real_keypoints(case):
    real, padding = case
    kp = np.concatenate([real, padding])
    for rule in (labelled, canonical):
        out = rule(kp)
        assert np.array_equal(out[len(real):], padding), rule.__name__  # the padding stays
        assert np.array_equal(out[:len(real)], rule(real)), rule.__name__  # as if there were none
        assert np.array_equal(rule(out), out)  # an order, applied again, changes nothing


def test_the_labels_rule_by_hand():
    # both ends seen alike (v = 1): the end further left first; only one end visible (v = 2): it first
    assert labelled(np.array([[9.0, 0, 1], [1.0, 0, 1], [5.0, 5.0, 0]])).tolist() == \
        [[1.0, 0, 1], [9.0, 0, 1], [5.0, 5.0, 0]]
    assert labelled(np.array([[1.0, 0, 1], [9.0, 0, 2], [0.0, 0.0, 0]])).tolist() == \
        [[9.0, 0, 2], [1.0, 0, 1], [0.0, 0.0, 0]]
    assert canonical(np.array([[1.0, 0, 1], [9.0, 0, 2], [0.0, 0.0, 0]])).tolist() == \
        [[1.0, 0, 1], [9.0, 0, 2], [0.0, 0.0, 0]]
