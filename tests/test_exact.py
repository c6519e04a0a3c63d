"""The byte path's arithmetic (graspme_bench.exact) is plain IEEE-754 in the written order:
checked bit for bit against Python floats (one double operation at a time, no BLAS, no FMA)
and against numpy's own products to rounding."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from graspme_bench import exact

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


def py_dot(x, y):
    s = x[0] * y[0]
    for a, b in zip(x[1:], y[1:], strict=True):
        s = s + a * b
    return s


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 5).flatmap(lambda n: st.tuples(st.lists(finite, min_size=n, max_size=n),
                                                     st.lists(finite, min_size=n, max_size=n))))
def test_dot_is_the_left_to_right_sum_of_products(xy):
    x, y = xy
    assert float(exact.dot(np.array(x), np.array(y))) == py_dot(x, y)
    assert float(exact.norm(np.array(x))) == math.sqrt(py_dot(x, x))


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 4), st.integers(1, 4), st.integers(1, 4), st.data())
def test_matmul_entries_are_python_dots_and_match_numpy(n, k, m, data):
    a = np.array(data.draw(st.lists(st.lists(finite, min_size=k, max_size=k), min_size=n, max_size=n)))
    b = np.array(data.draw(st.lists(st.lists(finite, min_size=m, max_size=m), min_size=k, max_size=k)))
    got = exact.matmul(a, b)
    assert got.shape == (n, m)
    for i in range(n):
        for j in range(m):
            assert got[i, j] == py_dot(a[i].tolist(), b[:, j].tolist())
    np.testing.assert_allclose(got, a @ b, rtol=1e-12, atol=1e-9)
    assert np.array_equal(exact.matmul(a[0], b), got[0])  # vector @ matrix
    assert np.array_equal(exact.matmul(a, b[:, 0]), got[:, 0])  # matrix @ vector


def test_transform_and_cross_agree_with_numpy():
    rng = np.random.default_rng(0)
    p, r, t = rng.normal(size=(50, 3)), rng.normal(size=(3, 3)), rng.normal(size=3)
    np.testing.assert_allclose(exact.transform(p, r, t), p @ r.T + t, rtol=1e-12, atol=1e-12)
    assert np.array_equal(exact.transform(p, r, t), exact.matmul(p, r.T) + t)  # the same sums
    big = rng.normal(size=(40, 3))  # matmul's two paths (Python floats for small, numpy) agree
    assert np.array_equal(exact.matmul(big, r), np.array([exact.matmul(row, r) for row in big]))
    np.testing.assert_array_equal(exact.cross(p, p[::-1]), np.cross(p, p[::-1]))
    c, s = exact.cos_sin(np.linspace(-7, 7, 101))
    assert c.tolist() == [math.cos(x) for x in np.linspace(-7, 7, 101).tolist()]
    assert s.tolist() == [math.sin(x) for x in np.linspace(-7, 7, 101).tolist()]
