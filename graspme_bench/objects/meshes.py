"""Procedural part meshes in numpy: closed, outward-wound triangle meshes plus convex pieces.

Every builder returns a `PartMesh`: the visual surface (vertices [V, 3] m, faces [F, 3]) and
the convex pieces that make up its collision geometry, each a point set whose convex hull lies
inside the part (a cup's wall is cut into sectors, a bent tube into short segments), so a
compound of them collides where the visible shape is and never bridges a concavity.
Built with numpy only, so the official splits do not depend on a mesh library's version.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from graspme_bench import exact
from graspme_bench.exact import cross

_BOX_FACES = np.array(
    [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
     (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)], dtype=np.int64)


@dataclass(frozen=True)
class PartMesh:
    vertices: np.ndarray  # [V, 3] float64, metres
    faces: np.ndarray  # [F, 3] int64, counter-clockwise seen from outside
    pieces: tuple[np.ndarray, ...]  # convex pieces, each [P, 3] float64

    def transformed(self, rotation: np.ndarray, translation: np.ndarray) -> PartMesh:
        f = lambda v: exact.transform(v, rotation, translation)  # noqa: E731
        return PartMesh(f(self.vertices), self.faces, tuple(f(p) for p in self.pieces))


def rotation_rpy(rpy_deg: tuple[float, float, float]) -> np.ndarray:
    """Rotation matrix of extrinsic x-y-z angles in degrees (pybullet's Euler convention)."""
    r, p, y = (math.radians(a) for a in rpy_deg)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return exact.matmul(exact.matmul(rz, ry), rx)


def box(size: tuple[float, float, float]) -> PartMesh:
    h = np.asarray(size, dtype=np.float64) / 2.0
    bits = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)], dtype=np.float64)
    v = (bits * 2.0 - 1.0) * h
    return PartMesh(v, _BOX_FACES.copy(), (v.copy(),))


def revolve(profile: list[tuple[float, float]], segments: int) -> tuple[np.ndarray, np.ndarray, list]:
    """Revolve an (r, z) profile about the z axis.

    The profile runs from the axis at the bottom, counter-clockwise in the (r, z) half-plane,
    back to the axis (end points with r = 0 become poles). Angle 0 lies on +x, so a point
    (r, 0, z) between two profile points lies exactly on the faceted surface.
    Returns vertices, faces and the index ring of every profile point.
    """
    cos, sin = _angles(segments)
    n, rings, faces, ring_of, pole_of = _revolve_topology(tuple(r <= 0.0 for r, _ in profile), segments)
    prof = np.array(profile, dtype=np.float64).reshape(-1, 2)
    v = np.zeros((n, 3))
    rows = np.array([rings[i] for i in ring_of], dtype=np.int64).reshape(-1, segments)
    r, z = prof[list(ring_of), 0][:, None], prof[list(ring_of), 1][:, None]
    v[rows, 0], v[rows, 1], v[rows, 2] = r * cos, r * sin, z
    v[[rings[i][0] for i in pole_of], 2] = prof[list(pole_of), 1]
    return v, faces, list(rings)


@lru_cache(maxsize=64)
def _angles(segments: int) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of `segments` angles evenly round from 0 (kept: every part reuses them)."""
    theta = np.arange(segments) * (2.0 * math.pi / segments)
    c, s = exact.cos_sin(theta)
    return _frozen(c), _frozen(s)


@lru_cache(maxsize=256)
def _revolve_topology(poles: tuple[bool, ...], segments: int):
    """What a revolved profile's mesh is made of besides its coordinates, a function of which
    profile points are poles: vertex count, each point's index ring, the faces, and which
    points are rings and which poles."""
    rings: list[np.ndarray] = []
    n = 0
    for pole in poles:
        rings.append(np.full(segments, n) if pole else np.arange(n, n + segments))
        n += 1 if pole else segments
    faces = []
    j = np.arange(segments)
    k = (j + 1) % segments
    for a, b, a_pole, b_pole in zip(rings[:-1], rings[1:], poles[:-1], poles[1:], strict=True):
        if not a_pole:
            faces.append(np.stack([a[j], a[k], b[j]], axis=1))
        if not b_pole:
            faces.append(np.stack([a[k], b[k], b[j]], axis=1))
    ring_of = tuple(i for i, p in enumerate(poles) if not p)
    pole_of = tuple(i for i, p in enumerate(poles) if p)
    return (n, tuple(_frozen(r) for r in rings), _frozen(np.concatenate(faces).astype(np.int64)),
            ring_of, pole_of)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False  # shared from a cache: nobody may change it
    return a


def _closed_profile(profile: list[tuple[float, float]]) -> list[tuple[float, float]]:
    prof = list(profile)
    if prof[0][0] > 0:
        prof.insert(0, (0.0, prof[0][1]))
    if prof[-1][0] > 0:
        prof.append((0.0, prof[-1][1]))
    return prof


def lathe(profile: list[tuple[float, float]], segments: int = 32) -> PartMesh:
    """A solid of revolution; `profile` is [(r, z), ...]. The points off the axis (r > 0) must
    have z increasing; an end point on the axis (r = 0) is a pole and may lie inside the first
    or last ring, making a dimple. One convex piece (a frustum) per pair of consecutive rings,
    plus a cone for a pole that sticks out, so a waist stays concave; a dimple is closed flat
    by its ring in the collision geometry (an apple rests on its dimple's rim)."""
    if any(r < 0 for r, _ in profile):
        raise ValueError("lathe profile: r must be >= 0")
    body = [(r, z) for r, z in profile if r > 0]
    if len(body) < 1 or any(r <= 0 for r, _ in profile[1:-1]):
        raise ValueError("lathe profile: only the end points may lie on the axis (r = 0)")
    zs = [z for _, z in body]
    if any(b <= a for a, b in zip(zs, zs[1:], strict=False)):
        raise ValueError("lathe profile: z must increase strictly along the points with r > 0")
    prof = _closed_profile(profile)
    v, f, rings = revolve(prof, segments)
    pieces = []
    for i, (a, b) in enumerate(zip(rings[:-1], rings[1:], strict=True)):
        pts = v[np.unique(np.concatenate([a, b]))]
        if len(pts) <= segments:  # a cap disc (pole at the ring's height) or an inward pole
            continue
        if i == 0 and prof[0][1] >= prof[1][1]:  # dimple at the bottom
            continue
        if i == len(rings) - 2 and prof[-1][1] <= prof[-2][1]:  # dimple at the top
            continue
        if np.ptp(pts[:, 2]) > 0:
            pieces.append(pts)
    return PartMesh(v, f, tuple(pieces))


def cylinder(radius: float, height: float, radius_y: float | None = None, segments: int = 32) -> PartMesh:
    """A cylinder along z, centred at the origin; elliptic when `radius_y` is given."""
    m = lathe([(radius, -height / 2), (radius, height / 2)], segments)
    if radius_y is not None:
        s = np.array([1.0, radius_y / radius, 1.0])
        m = PartMesh(m.vertices * s, m.faces, tuple(p * s for p in m.pieces))
    return PartMesh(m.vertices, m.faces, (m.vertices.copy(),))


def capsule(radius: float, height: float, segments: int = 24) -> PartMesh:
    """A cylinder of length `height` along z with hemispherical ends (total length height + 2r)."""
    rings = max(3, segments // 4)
    prof = []
    for i in range(rings + 1):  # bottom hemisphere, from the pole up to the equator
        a = math.pi / 2 * i / rings
        prof.append((radius * math.sin(a), -height / 2 - radius * math.cos(a)))
    for i in range(rings + 1):
        a = math.pi / 2 * i / rings
        prof.append((radius * math.cos(a), height / 2 + radius * math.sin(a)))
    v, f, _ = revolve(prof, segments)
    return PartMesh(v, f, (v.copy(),))


def ellipsoid(radii: tuple[float, float, float], segments: int = 24) -> PartMesh:
    rings = max(4, segments // 2)
    prof = [(math.sin(math.pi * i / rings), -math.cos(math.pi * i / rings)) for i in range(rings + 1)]
    prof[0], prof[-1] = (0.0, -1.0), (0.0, 1.0)
    v, f, _ = revolve(prof, segments)
    v = v * np.asarray(radii, dtype=np.float64)
    return PartMesh(v, f, (v.copy(),))


def cup(radius: float, height: float, wall: float, bottom: float, segments: int = 24) -> PartMesh:
    """An open cup standing on z = 0: outer radius, total height, wall and bottom thickness.
    Convex pieces: the bottom disc and one piece per wall sector."""
    inner = radius - wall
    if inner <= 0 or bottom >= height:
        raise ValueError("cup: wall must be thinner than the radius and bottom lower than the height")
    prof = [(0.0, 0.0), (radius, 0.0), (radius, height), (inner, height), (inner, bottom), (0.0, bottom)]
    v, f, rings = revolve(prof, segments)
    pieces = [np.concatenate([v[rings[1]], v[rings[1]] * [1, 1, 0] + [0, 0, bottom]])]
    outer_top, inner_top, inner_bot = rings[2], rings[3], rings[4]
    outer_bot = v[rings[1]] * [1, 1, 0] + [0, 0, bottom]
    k = (np.arange(segments) + 1) % segments  # sector j runs from angle j to angle k
    sectors = np.stack([v[outer_top], v[outer_top[k]], v[inner_top], v[inner_top[k]],
                        v[inner_bot], v[inner_bot[k]], outer_bot, outer_bot[k]], axis=1)
    pieces.extend(sectors)
    return PartMesh(v, f, tuple(pieces))


def arc_tube(bend_radius: float, angle_from: float, angle_to: float, radii: list[float],
             segments: int = 12, sides: int = 16) -> PartMesh:
    """A round tube bent along an arc in the x-z plane: the centreline is
    bend_radius * (cos a, 0, sin a) for a from angle_from to angle_to (degrees). Its radius
    runs linearly through `radii`, spaced evenly along the arc. A full 360-degree arc is a
    closed ring (a torus). One convex piece per segment."""
    span = angle_to - angle_from
    closed = abs(abs(span) - 360.0) < 1e-9
    if span <= 0 or span > 360.0:
        raise ValueError("arc_tube: need angle_from < angle_to <= angle_from + 360")
    stations = segments if closed else segments + 1
    t = np.arange(stations) / segments
    a = np.radians(angle_from + span * t)
    rr = np.interp(t, np.linspace(0.0, 1.0, len(radii)), np.asarray(radii, dtype=np.float64))
    cos_phi, sin_phi = _angles(sides)
    ca, sa = exact.cos_sin(a)
    n = np.stack([ca, np.zeros_like(a), sa], axis=1)  # [S, 3] radial
    ey = np.array([0.0, 1.0, 0.0])
    centre = bend_radius * n
    ring = (centre[:, None, :] + rr[:, None, None] * (cos_phi[None, :, None] * n[:, None, :]
            + sin_phi[None, :, None] * ey[None, None, :]))  # [S, sides, 3]
    v = ring.reshape(-1, 3)
    faces = _tube_faces(segments, sides, closed)
    if not closed:
        v = np.concatenate([v, centre[:1], centre[-1:]])
    pieces = tuple(np.concatenate([ring[s], ring[(s + 1) % stations]]) for s in range(segments))
    return PartMesh(v, faces, pieces)


@lru_cache(maxsize=64)
def _tube_faces(segments: int, sides: int, closed: bool) -> np.ndarray:
    """The faces of an arc_tube: quads between consecutive rings, fans closing an open one."""
    stations = segments if closed else segments + 1
    idx = np.arange(stations * sides).reshape(stations, sides)
    j = np.arange(sides)
    k = (j + 1) % sides
    faces = []
    for s in range(segments):
        s1 = (s + 1) % stations
        faces.append(np.stack([idx[s, j], idx[s, k], idx[s1, j]], axis=1))
        faces.append(np.stack([idx[s, k], idx[s1, k], idx[s1, j]], axis=1))
    if not closed:
        c0, c1 = stations * sides, stations * sides + 1
        faces.append(np.stack([np.full(sides, c0), idx[0, k], idx[0, j]], axis=1))
        faces.append(np.stack([np.full(sides, c1), idx[-1, j], idx[-1, k]], axis=1))
    return _frozen(np.concatenate(faces).astype(np.int64))


def volume_and_centroid(vertices: np.ndarray, faces: np.ndarray) -> tuple[float, np.ndarray]:
    """Signed volume (m^3; positive for an outward-wound closed mesh) and its centroid."""
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    vol6 = exact.dot(a, cross(b, c))
    vol = vol6.sum() / 6.0
    if abs(vol) < 1e-15:
        return 0.0, vertices.mean(axis=0)
    centroid = ((a + b + c) * vol6[:, None]).sum(axis=0) / (24.0 * vol)
    return float(vol), centroid


def closest_points(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """For each point [N, 3], the closest point on the triangle mesh (Ericson, RTCD 5.1.5).

    Only triangles whose bounding box lies within some point's nearest-vertex distance can
    hold a closest point, so only those are solved; they keep their order, so a tie resolves
    as it would over all triangles and the result is the same."""
    p = np.asarray(points, dtype=np.float64)[:, None, :]  # [N, 1, 3] against [1, F, 3]
    tri = vertices[faces]  # [F, 3 corners, 3]
    lo, hi = tri.min(axis=1)[None], tri.max(axis=1)[None]
    bound = ((vertices[None] - p) ** 2).sum(axis=2).min(axis=1)  # [N]
    gap = ((np.maximum(lo - p, 0.0) + np.maximum(p - hi, 0.0)) ** 2).sum(axis=2)  # [N, F]
    near = np.flatnonzero((gap <= bound[:, None] * (1 + 1e-9) + 1e-18).any(axis=0))
    a, b, c = (tri[near, i][None] for i in range(3))
    q = _closest_on_triangles(p, a, b, c)  # [N, F', 3]
    best = np.argmin(((q - p) ** 2).sum(axis=2), axis=1)
    return q[np.arange(len(p)), best]


def winding_numbers(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Generalised winding number [N] of each point with the closed, outward-facing triangle
    mesh: 1 inside, 0 outside (the solid angles of its triangles, Van Oosterom and Strackee);
    a union of overlapping closed parts counts each part that contains the point."""
    p = np.asarray(points, dtype=np.float64)[:, None, :]
    a, b, c = (vertices[faces[:, i]][None] - p for i in range(3))  # [N, F, 3]
    la, lb, lc = (exact.norm(x) for x in (a, b, c))
    dot = exact.dot
    det = dot(a, cross(b, c))
    div = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb
    return (2 * np.arctan2(det, div)).sum(axis=1) / (4 * np.pi)


def _closest_on_triangles(p, a, b, c):
    """Closest points of p [N, 1, 3] on triangles a, b, c [1, F, 3]: [N, F, 3]."""
    dot = exact.dot
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2, d3, d4, d5, d6 = dot(ab, ap), dot(ac, ap), dot(ab, bp), dot(ac, bp), dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    shape = np.broadcast_shapes(p.shape, a.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        res = np.broadcast_to(a + ab * (vb * denom)[..., None] + ac * (vc * denom)[..., None], shape).copy()
        for m, q in (
            ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * (d1 / (d1 - d3))[..., None]),  # edge ab
            ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * (d2 / (d2 - d6))[..., None]),  # edge ac
            ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
             b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[..., None]),  # edge bc
            # vertex regions last: they take precedence
            ((d1 <= 0) & (d2 <= 0), a), ((d3 >= 0) & (d4 <= d3), b), ((d6 >= 0) & (d5 <= d6), c),
        ):
            res[m] = np.broadcast_to(q, shape)[m]
    return np.nan_to_num(res, nan=np.inf)
