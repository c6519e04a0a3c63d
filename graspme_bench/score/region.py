"""The region a manifold covers in the image, computed from its geometry (docs/METRICS.md).

The region: the points within width / 2 of the polyline through the keypoints in order (the
distance to a segment, so round ends and joints), plus, for surfaces, the polygon's interior
(even-odd rule). A pixel is covered by the fraction of it inside the region, taken from its
centre's distance: the IoU of two coverages is then the IoU of the regions' areas. Each
manifold is rasterized once, into a window of its own (a Patch), and two patches are compared
on the rectangle where they overlap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def _segments(pts: np.ndarray, closed: bool) -> list[tuple[np.ndarray, np.ndarray]]:
    """The polyline's segments (the closing one too for a surface), each with its end points in
    a fixed order (the smaller (x, y) first), so that the arithmetic on a segment is the same
    whichever way the polyline runs or wherever a surface's vertex list starts."""
    ends = [(pts[i], pts[i + 1]) for i in range(len(pts) - 1)]
    if closed:
        ends.append((pts[-1], pts[0]))
    return [(a, b) if (a[0], a[1]) <= (b[0], b[1]) else (b, a) for a, b in ends]


def rasterize(points: np.ndarray, manifold: str, width: float, origin: tuple[int, int],
              size: tuple[int, int]) -> np.ndarray:
    """The manifold through `points` [n, 2] (pixels) as each pixel's coverage in [0, 1], an
    array of `size` (w, h) whose top-left pixel is at `origin`.

    The region is geometric: the points within width / 2 of the polyline (the distance to a
    segment, so round ends and joints), plus, for surfaces, the polygon's interior (even-odd
    rule). A pixel whose centre lies at distance d from the polyline is covered
    clip(0.5 + width / 2 - d, 0, 1): its area inside the region where the edge crosses it
    straight, so the IoU of two coverages is the IoU of the regions' areas (within 1 point of
    a 16 x 16 supersampling; the bare set of pixel centres within width / 2 was up to 6.6 points
    off at width 3). Exact arithmetic on each segment with its ends in a fixed order, no drawing
    library: the same coverage whichever way the polyline runs or where a surface's vertices
    start."""
    w, h = size
    pts = np.asarray(points, dtype=np.float64) - np.asarray(origin, dtype=np.float64)
    cover = np.zeros((h, w), dtype=np.float64)
    r = width / 2
    reach = r + 0.5  # beyond it a pixel is not covered at all
    closed = manifold == "surface" and len(pts) > 2
    segs = _segments(pts, closed) if len(pts) > 1 else [(pts[0], pts[0])]
    # Python floats for the per-segment scalars (numpy's scalars cost ~10x more per operation);
    # the same IEEE arithmetic, in the same order, as the array expression
    # clip(0.5 + r - |p - a - clip(((p - a) . d) / |d|^2, 0, 1) d|, 0, 1)
    for (ax, ay), (bx, by) in (((float(a[0]), float(a[1])), (float(b[0]), float(b[1]))) for a, b in segs):
        x0 = max(math.floor(min(ax, bx) - reach), 0)
        y0 = max(math.floor(min(ay, by) - reach), 0)
        x1 = min(math.ceil(max(ax, bx) + reach) + 1, w)
        y1 = min(math.ceil(max(ay, by) + reach) + 1, h)
        if x0 >= x1 or y0 >= y1:
            continue
        px = np.arange(x0, x1, dtype=np.float64)[None, :] + 0.5 - ax
        py = np.arange(y0, y1, dtype=np.float64)[:, None] + 0.5 - ay
        dx, dy = bx - ax, by - ay
        length2 = dx * dx + dy * dy
        if length2 > 0:
            t = px * dx + py * dy
            t /= length2
            np.maximum(t, 0.0, out=t)  # clip to [0, 1], as ufuncs (np.clip's wrapper costs more)
            np.minimum(t, 1.0, out=t)
            ex = t * dx
            np.subtract(px, ex, out=ex)
            t *= dy
            np.subtract(py, t, out=t)
            ey = t
        else:  # a point: the distance to a
            ex, ey = np.repeat(px, y1 - y0, axis=0), py.copy()
        ex *= ex
        ey *= ey
        ex += ey
        np.sqrt(ex, out=ex)
        np.subtract(0.5 + r, ex, out=ex)
        np.minimum(ex, 1.0, out=ex)
        # the cover is >= 0 already: the maximum with it clips the coverage at 0 as well
        np.maximum(cover[y0:y1, x0:x1], ex, out=cover[y0:y1, x0:x1])
    if closed:
        inside = np.zeros((h, w), dtype=bool)
        cx = np.arange(w, dtype=np.float64) + 0.5
        cy = np.arange(h, dtype=np.float64) + 0.5
        for a, b in segs:
            if a[1] == b[1]:
                continue  # a horizontal edge crosses no row of centres' half-lines
            lo, hi = (a, b) if a[1] < b[1] else (b, a)
            # the rows lo <= cy < hi, a range (half-open: a shared vertex counts once)
            r0, r1 = np.searchsorted(cy, (lo[1], hi[1])).tolist()
            if r0 >= r1:
                continue
            xs = lo[0] + (cy[r0:r1] - lo[1]) * (hi[0] - lo[0]) / (hi[1] - lo[1])
            inside[r0:r1] ^= cx[None, :] < xs[:, None]
        cover[inside] = 1.0  # the interior is at least width / 2 >= 1.5 px from the band's edge
    return cover


@dataclass(frozen=True)
class Patch:
    """A manifold's coverage in the window of the image whose top-left pixel is (x0, y0)."""

    x0: int
    y0: int
    cover: np.ndarray  # [h, w] in [0, 1]
    area: float  # its sum


def patch(points: np.ndarray, manifold: str, width: float, limit: float) -> Patch:
    """The manifold through `points` [n, 2] rasterized in its own window; coordinates clipped to
    [-limit, 2 * limit] (a keypoint far off the image must not make a window of any size)."""
    pts = np.minimum(np.maximum(np.asarray(points, dtype=np.float64), -limit), 2 * limit)
    (lx, ly), (hx, hy) = pts.min(axis=0).tolist(), pts.max(axis=0).tolist()
    x0, y0 = math.floor(lx - width / 2 - 1), math.floor(ly - width / 2 - 1)
    x1, y1 = math.ceil(hx + width / 2 + 1), math.ceil(hy + width / 2 + 1)
    cover = rasterize(pts, manifold, width, (x0, y0), (x1 - x0, y1 - y0))
    return Patch(x0, y0, cover, float(cover.sum()))


def patch_iou(a: Patch, b: Patch) -> float:
    """IoU of two coverages: sum of the pixel-wise minimum over sum of the maximum."""
    ha, wa = a.cover.shape
    hb, wb = b.cover.shape
    x0, y0 = max(a.x0, b.x0), max(a.y0, b.y0)
    x1, y1 = min(a.x0 + wa, b.x0 + wb), min(a.y0 + ha, b.y0 + hb)
    inter = 0.0
    if x0 < x1 and y0 < y1:
        inter = float(np.minimum(a.cover[y0 - a.y0:y1 - a.y0, x0 - a.x0:x1 - a.x0],
                                 b.cover[y0 - b.y0:y1 - b.y0, x0 - b.x0:x1 - b.x0]).sum())
    union = a.area + b.area - inter
    return inter / union if union > 0 else 0.0
