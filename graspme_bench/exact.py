"""Arithmetic whose results do not depend on the CPU: the only linear algebra on the byte path.

The official bytes must be the same on every x86-64 machine (docs/FORMAT.md, "Floats"). numpy's
`@`, `np.dot`, `np.linalg.norm` of a vector and `np.einsum` hand small products to BLAS or to
SIMD kernels chosen at run time (OpenBLAS picks Prescott, Haswell, SkylakeX... by CPU; with FMA
or without, in its own summation order), and numpy's vectorised exp, log, arctan, arccos... use
SVML on AVX-512 machines only: the last bit of a result then depends on the machine, and one
changed bit in a camera matrix, a pose fed to pybullet or a keypoint changes a file.

Here every product is an element-wise multiply and every sum an element-wise add, in the written
order (x0*y0 + x1*y1) + x2*y2: IEEE-754 makes each of those exact-rounded, and an element-wise
ufunc call cannot fuse them into an FMA, so any CPU gives the same bits. Transcendental
functions come from Python's `math` (the C library, one scalar path), never numpy's ufuncs.
"""

from __future__ import annotations

import math

import numpy as np


def dot(a, b) -> np.ndarray:
    """Dot products along the last axis of [..., n] arrays (broadcast), summed left to right."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    s = a[..., 0] * b[..., 0]
    for j in range(1, a.shape[-1]):
        s = s + a[..., j] * b[..., j]
    return s


def norm(a) -> np.ndarray:
    """Euclidean lengths along the last axis (sqrt is correctly rounded everywhere)."""
    return np.sqrt(dot(a, a))


def matmul(a, b) -> np.ndarray:
    """a @ b for a [n, k] or [k] and b [k, m] or [k], each entry summed left to right over k."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    vec_a, vec_b = a.ndim == 1, b.ndim == 1
    a2, b2 = a[None, :] if vec_a else a, b[:, None] if vec_b else b
    if a2.shape[1] != b2.shape[0]:
        raise ValueError(f"matmul: shapes {a.shape} and {b.shape} do not align")
    if a2.size <= 16 and b2.size <= 16:  # a matrix of a pose or a camera: Python floats are
        A, B = a2.tolist(), b2.tolist()  # the same IEEE operations, without numpy's call costs
        rows = []
        for r in A:
            row = []
            for m in range(len(B[0])):
                x = r[0] * B[0][m]
                for j in range(1, len(r)):
                    x = x + r[j] * B[j][m]
                row.append(x)
            rows.append(row)
        out = np.array(rows)
    else:
        out = a2[:, 0, None] * b2[0][None, :]
        for j in range(1, a2.shape[1]):
            out = out + a2[:, j, None] * b2[j][None, :]
    if vec_a and vec_b:
        return out[0, 0]
    return out[0] if vec_a else out[:, 0] if vec_b else out


def transform(points, rotation, translation=None) -> np.ndarray:
    """points [N, 3] @ rotation.T + translation: points moved by a rotation [3, 3] (and shift).
    The same sums as matmul(points, rotation.T), written out (it is called for every part)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(rotation, dtype=np.float64)
    out = p[:, 0, None] * r[:, 0][None, :]
    out = out + p[:, 1, None] * r[:, 1][None, :]
    out = out + p[:, 2, None] * r[:, 2][None, :]
    return out if translation is None else out + np.asarray(translation, dtype=np.float64)


def cross(a, b) -> np.ndarray:
    """The cross product of [..., 3] vectors (broadcast)."""
    a, b = np.asarray(a), np.asarray(b)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def cos_sin(angles) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of each angle (radians), from the C library one value at a time."""
    flat = np.asarray(angles, dtype=np.float64).ravel().tolist()
    shape = np.shape(angles)
    return (np.array([math.cos(x) for x in flat]).reshape(shape),
            np.array([math.sin(x) for x in flat]).reshape(shape))
