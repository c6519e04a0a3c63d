"""`depth-planner`: the grasp track's non-manifold reference. An analytic grasp planner that reads
the depth image and the camera alone (no learning, no labels, no segmentation): it emits planar
grasp rectangles (docs/GRASPING.md, "Any grasp planner") that `grasp-eval` tries like any
planner's.

1. Every pixel is lifted to 3-D with the camera; what stands more than 4 mm above the table top
   (z = 0, as the grasp protocol's) is foreground, less the pixels where the height jumps by 2 cm
   or more to a neighbour (the edge between an object and one behind or under it).
2. Its 4-connected blobs of at least `min_pixels` pixels are the objects it sees.
3. Each blob's principal axis (as the `axis` baseline's) is the direction the jaws lie along;
   the fingers close across it, antipodally on the blob's two sides. Rectangles at the blob's
   pixel nearest its centre and at the pixels nearest the quarter points of its axis (10th-90th
   percentile), opening the blob's width across the axis plus 4 px (at most the gripper's stroke
   at that depth), jaw 20 mm.
4. Score: 1 - width / stroke (a narrow part fits the hand best), the centre grasp first."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from graspme_bench.baselines.options import Option
from graspme_bench.dataset.layout import read_annotations, read_image

MIN_HEIGHT = 0.004  # m above the table: what is lower is table (the grasp protocol's rule)
MAX_JUMP = 0.02  # m of height between neighbours: an edge between objects
STROKE = 0.085  # m: the benchmark gripper's (grasp/gripper.py)
JAW = 0.02  # m: its fingers' width


def heights(depth_m: np.ndarray, K: np.ndarray, world_to_camera: np.ndarray) -> np.ndarray:
    """World height (z) of the surface at every pixel (the pixel's centre)."""
    h, w = depth_m.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    rays = np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(K).T
    cam = rays * depth_m[..., None]
    R, t = world_to_camera[:3, :3], world_to_camera[:3, 3]
    return ((cam - t) @ R)[..., 2]


def blobs(height: np.ndarray, far_mask: np.ndarray, min_pixels: int) -> list[np.ndarray]:
    """Pixel lists [n, 2] (x, y) of the foreground's connected parts, largest first."""
    from scipy import ndimage

    fg = (height > MIN_HEIGHT) & ~far_mask
    jump = np.zeros_like(fg)
    dx = np.abs(np.diff(height, axis=1)) >= MAX_JUMP
    dy = np.abs(np.diff(height, axis=0)) >= MAX_JUMP
    jump[:, :-1] |= dx
    jump[:, 1:] |= dx
    jump[:-1, :] |= dy
    jump[1:, :] |= dy
    labels, n = ndimage.label(fg & ~jump)
    out = []
    for i in range(1, n + 1):
        ys, xs = np.nonzero(labels == i)
        if len(xs) >= min_pixels:
            out.append(np.stack([xs, ys], axis=1) + 0.5)
    return sorted(out, key=lambda p: (-len(p), p[0, 1], p[0, 0]))


def blob_rectangles(pixels: np.ndarray, metres_per_px: float, mpp_at=None) -> list[dict]:
    """Up to 3 rectangles across a blob's principal axis (centre first); `metres_per_px` at the
    blob's median depth, `mpp_at(pixel)` at a rectangle's centre (its opening's cap)."""
    centre = pixels.mean(axis=0)
    d = pixels - centre
    _, vecs = np.linalg.eigh(d.T @ d)
    along = vecs[:, 1]
    across = np.array([-along[1], along[0]])
    t = d @ along
    lo, hi = np.percentile(t, [10.0, 90.0])
    width_px = float(np.ptp(d @ across)) + 4.0
    score = max(0.0, 1.0 - width_px * metres_per_px / STROKE)
    angle = math.degrees(math.atan2(across[1], across[0]))
    out = []
    for j, target in enumerate((0.0, lo + 0.25 * (hi - lo), hi - 0.25 * (hi - lo))):
        k = int(np.argmin((t - target) ** 2 + (d @ across) ** 2))  # the blob's pixel nearest it
        here = mpp_at(pixels[k]) if mpp_at else metres_per_px
        opening = min(width_px, 0.95 * STROKE / here)  # what the hand opens at that depth
        out.append({"center": [round(float(v), 2) for v in pixels[k]], "angle": round(angle, 3),
                    "opening": round(opening, 2), "jaw": round(JAW / here, 2),
                    "score": round(score * (1.0 - 0.01 * j), 6)})
    return out


class DepthPlanner:
    name = "depth-planner"
    description = "an analytic grasp planner on the depth image alone: rectangles across each blob's axis"
    output = "rectangles"  # a grasp planner: `baseline run` writes a rectangles file (docs/GRASPING.md)
    options = (
        Option("min_pixels", int, 30, "Blobs smaller than this (pixels) are ignored.", min=1, max=100000),
        Option("scenes", int, None, "Only the first N images of the subset (default: all).", min=1),
    )

    def predict(self, subset_dir: Path, options: dict) -> list[dict]:
        from graspme_bench.progress import Progress

        coco = read_annotations(subset_dir)
        images = sorted(coco["images"], key=lambda im: im["id"])[:options["scenes"]]
        bar = Progress(len(images), "depth-planner", unit="images", enabled=options.get("progress", True))
        out = []
        for im in images:
            depth = np.asarray(read_image(subset_dir, im["depth_file"]), dtype=np.float64)
            depth_m = depth * im["depth_scale"] / 1000.0
            K = np.asarray(im["K"], float)
            height = heights(depth_m, K, np.asarray(im["world_to_camera"], float))
            for pixels in blobs(height, depth_m >= float(im["far"]) * 0.999, options["min_pixels"]):
                cols, rows = (pixels - 0.5).astype(int).T
                z = float(np.median(depth_m[rows, cols]))
                def mpp_at(p, depth_m=depth_m, K=K):
                    return float(depth_m[int(p[1]), int(p[0])]) / float(K[0, 0])

                for r in blob_rectangles(pixels, z / float(K[0, 0]), mpp_at):
                    out.append({"image_id": im["id"], **r})
            bar.update()
        return out


plugin = DepthPlanner()
