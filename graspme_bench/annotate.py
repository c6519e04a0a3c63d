"""From a rendered scene to COCO labels: visible masks, boxes, keypoints and their visibility.

Visibility (COCO's convention, docs/FORMAT.md): v = 2 when the keypoint projects inside the
image and the render shows its own object there, its visible surface in front of the keypoint
by no more than the keypoint's depth inside its object (0 for a surface keypoint) plus
`DEPTH_TOLERANCE_M` (a pixel of tolerance at silhouettes, see keypoint_visibility); v = 1 when
it exists but is hidden (by another object, or by more of its own body than its own part) or
out of frame; v = 0 for padding. All of it is decided from the depth and segmentation of one
render.
"""

from __future__ import annotations

import math

import numpy as np
from pycocotools import mask as mask_utils

from graspme_bench.sim.camera import project
from graspme_bench.sim.physics import Pose
from graspme_bench.specs import ObjectDef

DEPTH_TOLERANCE_M = 0.006
COORD_DECIMALS = 4  # keypoint and box coordinates are stored to 1e-4 px


def instance_map(segmentation: np.ndarray, bodies: list[int]) -> np.ndarray:
    """pybullet body ids [H, W] to instance ids (object index + 1; 0 = table or background)."""
    out = np.zeros(segmentation.shape, dtype=np.uint8)
    for k, body in enumerate(bodies):
        out[segmentation == body] = k + 1
    return out


def keypoint_visibility(uv: np.ndarray, z: np.ndarray, instance_id: int, instances: np.ndarray,
                        depth: np.ndarray, inside: np.ndarray | None = None) -> np.ndarray:
    """Flags (1 or 2) for keypoints at pixel coordinates uv [k, 2] and camera depth z [k] (m),
    `inside` [k] metres within their object (None: all on the surface).

    Visible: its own pixel shows its object, the surface there at most `inside` + tolerance in
    front of the keypoint and at most the tolerance behind it. A pixel of tolerance at
    silhouettes: when its own pixel shows something *behind* that (the keypoint sits on the rim
    of its object's mask), one of the 8 neighbours showing its object so suffices. When its
    pixel shows anything further *in front* of it, it is hidden.
    """
    h, w = instances.shape
    flags = np.ones(len(uv), dtype=np.int64)
    inside = np.zeros(len(uv)) if inside is None else np.asarray(inside, dtype=np.float64)
    for i, ((u, v), zi, di) in enumerate(zip(uv, z, inside, strict=True)):
        if not (zi > 0 and 0 <= u < w and 0 <= v < h):
            continue
        px, py = int(math.floor(u)), int(math.floor(v))
        lo, hi = zi - di - DEPTH_TOLERANCE_M, zi + DEPTH_TOLERANCE_M  # the surface's allowed depths
        d = depth[py, px]
        if lo <= d <= hi:
            flags[i] = 2 if instances[py, px] == instance_id else 1
            continue
        if d < lo:  # something in front of the keypoint
            continue
        ys, xs = slice(max(py - 1, 0), py + 2), slice(max(px - 1, 0), px + 2)
        own = instances[ys, xs] == instance_id
        near = (depth[ys, xs] >= lo) & (depth[ys, xs] <= hi)
        if (own & near).any():
            flags[i] = 2
    return flags


def skeleton(k: int, manifold: str) -> list[list[int]]:
    """COCO skeleton (1-based pairs) of the manifold polyline; closed for surfaces."""
    edges = [[i, i + 1] for i in range(1, k)]
    if manifold == "surface" and k > 2:
        edges.append([k, 1])
    return edges


def categories(objects: list[ObjectDef], num_keypoints: int) -> list[dict]:
    cats = []
    for cid, d in enumerate(objects, start=1):
        names = [kp.name for kp in d.keypoints]
        names += [f"pad{j}" for j in range(1, num_keypoints - len(names) + 1)]
        cats.append({"id": cid, "name": d.name, "supercategory": "object", "keypoints": names,
                     "skeleton": skeleton(d.num_keypoints, d.manifold),
                     "manifold": d.manifold, "symmetry": d.symmetry,
                     "num_object_keypoints": d.num_keypoints})
    return cats


def _r(x: float) -> float:
    return round(float(x), COORD_DECIMALS)


def annotate_object(*, defn: ObjectDef, category_id: int, instance_id: int, ann_id: int,
                    image_id: int, vertices: np.ndarray, keypoints: np.ndarray, pose: Pose,
                    K: np.ndarray, world_to_camera: np.ndarray, instances: np.ndarray,
                    depth: np.ndarray, num_keypoints: int,
                    keypoint_depths: np.ndarray | None = None) -> dict | None:
    """The COCO annotation of one object, or None when no pixel of it is visible.
    keypoint_depths [k]: how far inside the object each keypoint lies (m; None: on the surface)."""
    mask = instances == instance_id
    area = int(np.count_nonzero(mask))
    if area == 0:
        return None
    # pycocotools wants column-major uint8: a view when `instances` is column-major already
    rle = mask_utils.encode(np.asfortranarray(mask).view(np.uint8))
    bbox = [_r(v) for v in mask_utils.toBbox(rle)]

    world_kp = pose.apply(keypoints)
    uv, z = project(world_kp, K, world_to_camera)
    vis = keypoint_visibility(uv, z, instance_id, instances, depth, keypoint_depths)
    if defn.set == "simple" and len(vis) >= 2 and vis[0] != 2 and vis[1] == 2:
        # symmetric swap: kp1 is visible whenever any keypoint is (the paper's rule)
        uv, world_kp, vis = uv[[1, 0]], world_kp[[1, 0]], vis[[1, 0]]
    origin = np.asarray(pose.position)[None, :]
    pad = num_keypoints - len(vis)
    o_uv, _ = project(origin, K, world_to_camera)
    kps: list[float] = []
    for (u, v), f in zip(uv, vis, strict=True):
        kps += [_r(u), _r(v), int(f)]
    for _ in range(pad):
        kps += [_r(o_uv[0, 0]), _r(o_uv[0, 1]), 0]
    kp3d = np.concatenate([world_kp, np.repeat(origin, pad, axis=0)]).reshape(-1)

    vuv, vz = project(pose.apply(vertices), K, world_to_camera)
    front = vuv[vz > 0]
    amodal = None
    if len(front):
        (x0, y0), (x1, y1) = front.min(axis=0), front.max(axis=0)
        amodal = [_r(x0), _r(y0), _r(x1 - x0), _r(y1 - y0)]
    return {
        "id": ann_id, "image_id": image_id, "category_id": category_id,
        "segmentation_id": instance_id, "iscrowd": 0, "area": area, "bbox": bbox,
        "bbox_amodal": amodal,
        "segmentation": {"size": [int(s) for s in rle["size"]], "counts": rle["counts"].decode("ascii")},
        "keypoints": kps, "num_keypoints": int((vis > 0).sum()),
        "keypoints_3d": [round(float(c), 7) for c in kp3d],
    }
