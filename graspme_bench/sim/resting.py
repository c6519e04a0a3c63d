"""Which face an object comes to rest on when put down on a flat table (pure geometry).

An object on a plane rests on a facet of its convex hull whose plane the centre of mass
projects into. Put down in a sampled orientation, it first touches with the facet that the
downward line from its centre of mass leaves the hull through; if the centre of mass does not
project into that facet it tips over the edge it projects beyond, onto the next facet, and so
on: each tip lowers the centre of mass, so the walk ends on a stable facet (the quasi-static
topple of Goldberg et al., "Part pose statistics", which trimesh's compute_stable_poses also
uses). Its result is the orientation the physics is left to settle from: the object lands flat
on a face it can stay on, instead of rolling for a second after a fall.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import ConvexHull

from graspme_bench import exact
from graspme_bench.exact import cross

DOWN = np.array([0.0, 0.0, -1.0])


class Facets:
    """The facets of a convex hull: coplanar triangles merged, each with its outward unit
    normal, plane offset (n . x + d = 0 on it, < 0 inside) and its boundary edges."""

    def __init__(self, points: np.ndarray):
        hull = ConvexHull(np.asarray(points, float))
        self.points = hull.points
        # qhull triangulates each merged facet with the facet's own hyperplane, so the triangles
        # of one facet carry equal equations; rounding only absorbs print-level noise.
        eq = np.ascontiguousarray(np.round(hull.equations, 9))
        rows = eq.view(np.dtype((np.void, eq.dtype.itemsize * eq.shape[1]))).ravel()
        _, first, facet_of = np.unique(rows, return_index=True, return_inverse=True)
        facet_of = facet_of.ravel()
        self.normals = hull.equations[first, :3]
        self.offsets = hull.equations[first, 3]
        # Boundary edges: triangle edges whose two triangles lie in different facets.
        tri = hull.simplices
        edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
        owner = np.tile(facet_of, 3)
        # neighbors[i, k] is the triangle opposite vertex k: edge (1,2) is opposite 0, etc.
        across = np.concatenate([hull.neighbors[:, 2], hull.neighbors[:, 0], hull.neighbors[:, 1]])
        other = facet_of[across]
        keep = other != owner
        self.edge_facet, self.edge_other = owner[keep], other[keep]
        self.edge_a_index, self.edge_b_index = edges[keep, 0], edges[keep, 1]
        self.edge_a, self.edge_b = self.points[self.edge_a_index], self.points[self.edge_b_index]
        centroids = np.zeros((len(first), 3))
        np.add.at(centroids, facet_of, self.points[tri].mean(axis=1))
        self.centroids = centroids / np.bincount(facet_of, minlength=len(first))[:, None]

    def plane_normal(self, f: int) -> np.ndarray:
        """Facet f's outward unit normal computed from its own vertices (the two that span it
        widest from its first vertex), so the result does not depend on qhull's arithmetic,
        only on which points form the facet."""
        idx = np.unique(np.concatenate([self.edge_a_index[self.edge_facet == f],
                                        self.edge_b_index[self.edge_facet == f]]))
        p = self.points[idx]
        p0 = p[0]
        p1 = p[int(np.argmax(((p - p0) ** 2).sum(axis=1)))]
        n = cross(p1 - p0, p - p0)
        n = n[int(np.argmax((n ** 2).sum(axis=1)))]
        n = n / exact.norm(n)
        return n if exact.dot(n, self.normals[f]) > 0 else -n

    def first_touched(self, com: np.ndarray, down: np.ndarray) -> int:
        """The facet the line from `com` along `down` leaves the hull through."""
        toward = exact.dot(self.normals, down)
        depth = -(exact.dot(self.normals, com) + self.offsets)  # distance from com to each plane
        t = np.where(toward > 1e-12, depth / np.where(toward > 1e-12, toward, 1.0), np.inf)
        return int(np.argmin(t))

    def tip(self, f: int, com: np.ndarray) -> int | None:
        """The facet the object tips onto from facet f, or None when f is stable: the centre
        of mass projects into f."""
        n = self.normals[f]
        p = com - (exact.dot(n, com) + self.offsets[f]) * n  # the centre of mass projected onto f's plane
        c = self.centroids[f]
        sel = np.flatnonzero(self.edge_facet == f)
        a, b = self.edge_a[sel], self.edge_b[sel]
        out = cross(b - a, n)  # in the plane, perpendicular to the edge ...
        out *= np.sign(exact.dot(out, a - c))[:, None]  # ... pointing out of f
        going = exact.dot(out, p - c)
        leaving = going > 1e-12
        if not leaving.any():
            return None
        t = np.full(len(sel), np.inf)
        t[leaving] = exact.dot(out[leaving], a[leaving] - c) / going[leaving]
        k = int(np.argmin(t))
        return None if t[k] >= 1.0 else int(self.edge_other[sel[k]])


def resting_facet(facets: Facets, com: np.ndarray, down: np.ndarray) -> int:
    """The stable facet reached from putting the hull down with `down` (object frame) as the
    direction of gravity."""
    f = facets.first_touched(com, down)
    for _ in range(len(facets.normals)):  # each tip lowers the centre of mass: no cycles
        g = facets.tip(f, com)
        if g is None:
            return f
        f = g
    return f


def _turn(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The smallest rotation (matrix) that takes unit vector u onto unit vector v."""
    w, c = cross(u, v), float(exact.dot(u, v))
    s = float(exact.norm(w))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        axis = cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis /= exact.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    k = w / s
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * kx + (1.0 - c) * exact.matmul(kx, kx)


def resting_rotation(points: np.ndarray, com: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """The rotation (object to world) an object held at `rotation` comes to rest in on a
    horizontal table: tipped the shortest way onto its stable facet, so its heading is kept."""
    facets = Facets(points)
    f = resting_facet(facets, np.asarray(com, float), exact.matmul(rotation.T, DOWN))
    return exact.matmul(_turn(exact.matmul(rotation, facets.plane_normal(f)), DOWN), rotation)


def quaternion(m: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method, the largest pivot)."""
    t = (m[0, 0] + m[1, 1]) + m[2, 2]
    if t > max(m[0, 0], m[1, 1], m[2, 2]):
        s = 2.0 * math.sqrt(1.0 + t)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        v = [0.0, 0.0, 0.0]
        v[i], v[j], v[k] = s / 4, (m[j, i] + m[i, j]) / s, (m[k, i] + m[i, k]) / s
        q = (*v, (m[k, j] - m[j, k]) / s)
    q = np.asarray(q, float)
    q /= exact.norm(q)
    return tuple(float(x) for x in (q if q[3] >= 0 else -q))
