"""The region a manifold covers in the image plane, and the IoU of two, from geometry
(docs/METRICS.md, "The manifold region").

The region: the points within width / 2 of the polyline through the keypoints in order (the
distance to a segment, so round ends and joints), plus, for surfaces, the polygon's interior
(even-odd rule). The IoU of two regions is the area of their intersection over the area of their
union, computed on the regions themselves (GEOS, through shapely), not on pixels: a pixel-wise
coverage loses how two regions overlap inside a pixel (the minimum of two coverages is not the
area both cover where their edges cross: 5.6 points off on two discs of width 3).

The round parts are polygons with QUAD_SEGS segments a quarter circle, inscribed: against the
analytic IoUs of offset bands (round ends) at 0-90 degrees, discs and rounded squares, widths
3-20, the IoU is within 0.04 points (tests/test_score.py). The region lives in the image plane,
not clipped to the frame (ground-truth keypoints outside the image are labelled too); only
coordinates beyond keypoint_bound(limit) = [-2 * limit, 3 * limit] (limit: the image's larger
side; the scorer refuses predictions beyond it) are moved onto that bound, so that a keypoint
given to these functions directly cannot make a region of any size.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.errors import GEOSException

QUAD_SEGS = 16  # segments a quarter circle: IoU within 0.04 points (8: 0.14; 32: 0.008)
# How far outside the image a keypoint may lie, in image sides (limit: the larger one): the truth's
# own keypoints outside the frame reach 1,135 px at 512 px on the official test subsets (1.22
# sides beyond the far edge: docs/METRICS.md)
BOUND_SIDES = 2


def keypoint_bound(limit: float) -> tuple[float, float]:
    """The interval every keypoint coordinate must lie in on an image whose larger side is
    `limit` pixels: [-2 * limit, 3 * limit], two image sides beyond either edge."""
    return -BOUND_SIDES * limit, (1 + BOUND_SIDES) * limit


def region(points: np.ndarray, manifold: str, width: float, limit: float):
    """The region of the manifold through `points` [n, 2] (pixels) as a shapely geometry; an
    empty one for no points."""
    return regions([(points, manifold, width, limit)])[0]


def regions(items: list[tuple[np.ndarray, str, float, float]]) -> np.ndarray:
    """The regions of many manifolds (points, manifold, width, limit) at once, as an object array
    of shapely geometries: GEOS builds them in one call a kind (lines, discs, surfaces)."""
    out = np.empty(len(items), dtype=object)
    lines: list[tuple[int, np.ndarray, float]] = []
    discs: list[tuple[int, np.ndarray, float]] = []
    surfaces: list[tuple[int, np.ndarray, float]] = []
    for i, (points, manifold, width, limit) in enumerate(items):
        lo, hi = keypoint_bound(limit)
        pts = np.minimum(np.maximum(np.asarray(points, dtype=np.float64).reshape(-1, 2), lo), hi)
        if len(pts) == 0:
            out[i] = shapely.Polygon()
        elif not (pts != pts[0]).any():  # one point, or all in one place: a disc
            discs.append((i, pts[0], width / 2))
        elif manifold == "surface" and len(pts) > 2:
            surfaces.append((i, _canonical(pts, True), width / 2))
        else:
            lines.append((i, _canonical(pts, False), width / 2))
    if discs:
        idx, centres, r = zip(*discs, strict=True)
        out[list(idx)] = shapely.buffer(shapely.points(np.array(centres)), np.array(r), quad_segs=QUAD_SEGS)
    for group, closed in ((lines, False), (surfaces, True)):
        if not group:
            continue
        idx, pts, r = zip(*group, strict=True)
        rings = [np.concatenate([p, p[:1]]) if closed else p for p in pts]
        band = shapely.buffer(_linestrings(rings), np.array(r), quad_segs=QUAD_SEGS)
        if closed:
            # the interior by the even-odd rule: GEOS's "linework" repair nodes the edges and
            # keeps the faces of odd parity (a pentagram's centre is outside)
            inside = shapely.polygons(shapely.linearrings(np.concatenate(rings), indices=np.repeat(
                np.arange(len(rings)), [len(q) for q in rings])))
            bad = ~shapely.is_valid(inside)
            if bad.any():
                inside[bad] = shapely.make_valid(inside[bad], method="linework")
            band = np.array([_union(b, p) for b, p in zip(band, inside, strict=True)], dtype=object)
        out[list(idx)] = band
    return out


def _linestrings(parts: list[np.ndarray]) -> np.ndarray:
    lengths = [len(p) for p in parts]
    return shapely.linestrings(np.concatenate(parts), indices=np.repeat(np.arange(len(parts)), lengths))


def _canonical(pts: np.ndarray, closed: bool) -> np.ndarray:
    """The polyline run from the end whose (x, y) is smaller (a closed one from its smallest
    vertex, towards the smaller neighbour): the same region is then the same polygon, vertex for
    vertex, whichever way the keypoints run or wherever a surface's list starts (IoU 1 exactly)."""
    rows = [tuple(p) for p in pts.tolist()]
    if not closed:
        return pts[::-1] if rows[::-1] < rows else pts
    i = min(range(len(rows)), key=rows.__getitem__)
    order = np.roll(np.arange(len(rows)), -i)
    if rows[order[-1]] < rows[order[1]]:
        order = np.concatenate([order[:1], order[1:][::-1]])
    return pts[order]


def _union(a, b):
    try:
        return shapely.union(a, b)
    except GEOSException:  # nearly coincident edges: snap to a 1e-9 px grid (OverlayNG's robust mode)
        return shapely.union(a, b, grid_size=1e-9)


def intersection_area(a, b) -> float:
    try:
        return float(shapely.area(shapely.intersection(a, b)))
    except GEOSException:
        return float(shapely.area(shapely.intersection(a, b, grid_size=1e-9)))


def ious(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """iou() of the regions a[i] and b[i], in one GEOS call for the intersections."""
    a, b = np.asarray(a, dtype=object), np.asarray(b, dtype=object)
    out = np.zeros(len(a))
    if len(a) == 0:
        return out
    same = shapely.equals_exact(a, b, 0.0)
    empty = shapely.is_empty(a) | shapely.is_empty(b)
    todo = np.flatnonzero(~same & ~empty)
    out[same & ~empty] = 1.0
    if len(todo):
        try:
            inter = shapely.area(shapely.intersection(a[todo], b[todo]))
        except GEOSException:  # one pair at a time, each with the fallback
            inter = np.array([intersection_area(x, y) for x, y in zip(a[todo], b[todo], strict=True)])
        union = shapely.area(a[todo]) + shapely.area(b[todo]) - inter
        out[todo] = np.where(union > 0, np.minimum(1.0, inter / np.where(union > 0, union, 1.0)), 0.0)
    return out


def iou(a, b) -> float:
    """Area of the intersection over area of the union of two regions (0 when either is empty).
    Equal geometries give 1 exactly."""
    return float(ious([a], [b])[0])
