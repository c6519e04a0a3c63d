"""From a rendered scene to COCO labels: visible masks, boxes, keypoints and their visibility.

Visibility (COCO's convention, docs/FORMAT.md): v = 1 when the keypoint is hidden by another
object, by another part of its own object (a mug's handle in front of its body; a surface
keypoint behind its own body), or lies out of frame; else v = 2; v = 0 for padding. Its own
object is asked along the ray through the keypoint (own_view: an interior keypoint is seen
through the part it lies in), other objects from the segmentation and depth of the render
(keypoint_visibility, a pixel of tolerance at silhouettes). A reversible type's keypoints
are listed in an order read off the image (reads_backwards).
"""

from __future__ import annotations

import math

import numpy as np
from pycocotools import mask as mask_utils

from graspme_bench import exact
from graspme_bench.keypoint_order import reads_backwards
from graspme_bench.objects import meshes
from graspme_bench.sim.camera import project
from graspme_bench.sim.physics import Pose
from graspme_bench.specs import ObjectDef

DEPTH_TOLERANCE_M = 0.006
EDGE_SLACK = 1e-9  # barycentric slack of the ray-triangle test
COORD_DECIMALS = 4  # keypoint and box coordinates are stored to 1e-4 px


def instance_map(segmentation: np.ndarray, bodies: list[int]) -> np.ndarray:
    """pybullet body ids [H, W] to instance ids (object index + 1; 0 = table or background)."""
    out = np.zeros(segmentation.shape, dtype=np.uint8)
    for k, body in enumerate(bodies):
        out[segmentation == body] = k + 1
    return out


def keypoint_visibility(uv: np.ndarray, z: np.ndarray, instance_id: int, instances: np.ndarray,
                        depth: np.ndarray, entry_z: np.ndarray | None = None,
                        blocked: np.ndarray | None = None) -> np.ndarray:
    """Flags (1 or 2) for keypoints at pixel coordinates uv [k, 2] and camera depth z [k] (m).
    `entry_z` [k]: the depth where the ray to each keypoint enters its own object (None: at the
    keypoint, as for a surface keypoint); `blocked` [k]: its own object hides it (own_view).

    Visible: not blocked, and its own pixel shows its object, the surface there between the
    entry depth (less the tolerance) and the keypoint (plus the tolerance). A pixel of tolerance
    at silhouettes: when its own pixel shows something *behind* that (the keypoint sits on the
    rim of its object's mask), one of the 8 neighbours showing its object so suffices. When its
    pixel shows anything further *in front*, it is hidden.
    """
    h, w = instances.shape
    flags = np.ones(len(uv), dtype=np.int64)
    entry_z = np.asarray(z, dtype=np.float64) if entry_z is None else np.asarray(entry_z, dtype=np.float64)
    blocked = np.zeros(len(uv), dtype=bool) if blocked is None else np.asarray(blocked, dtype=bool)
    for i, ((u, v), zi, ei) in enumerate(zip(uv, z, entry_z, strict=True)):
        if blocked[i] or not (zi > 0 and 0 <= u < w and 0 <= v < h):
            continue
        px, py = int(math.floor(u)), int(math.floor(v))
        lo, hi = ei - DEPTH_TOLERANCE_M, zi + DEPTH_TOLERANCE_M  # the surface's allowed depths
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


def _crossings(eye: np.ndarray, d: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Where the segments eye + s d[i] (s in (0, 1]) cross the triangles tri [F, 3, 3] (Moller
    and Trumbore's ray-triangle test, every ray at once): s [k, F], NaN where a ray misses."""
    v0 = tri[:, 0]
    e1, e2 = tri[:, 1] - v0, tri[:, 2] - v0
    o = eye[None, :] - v0
    q = exact.cross(o, e1)  # these two do not depend on the ray
    s_num = exact.dot(e2, q)
    p = exact.cross(d[:, None, :], e2[None])  # [k, F, 3]
    det = exact.dot(e1[None], p)
    ok = np.abs(det) > 1e-18
    inv = 1.0 / np.where(ok, det, 1.0)
    a = exact.dot(o[None], p) * inv
    b = exact.dot(d[:, None, :], q[None]) * inv
    s = s_num[None] * inv
    # A little slack at the edges: a ray through an edge or vertex shared by several triangles
    # is caught by at least one of them (own_view merges the repeats).
    hit = ok & (a >= -EDGE_SLACK) & (b >= -EDGE_SLACK) & (a + b <= 1 + EDGE_SLACK) & (s > 0) & (s <= 1)
    return np.where(hit, s, np.nan)


def own_view(eye: np.ndarray, points: np.ndarray, inside: np.ndarray, vertices: np.ndarray,
             faces: np.ndarray, asked: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """How the rays from the camera centre `eye` to an object's keypoints [k, 3] (world) meet
    the object itself (its mesh `vertices` [V, 3] in the world, `faces`): for each, whether its
    own object hides it, and the fraction of the ray at which it enters the object. `asked` [k]:
    the keypoints to ask about (default all; the others get False and 1.0).

    A surface keypoint is hidden by its object when the ray crosses the object's surface before
    it (by more than the tolerance): it lies behind its own body. An interior keypoint
    (`inside` [k] > 0) is seen through its own part: the ray must enter the object once and not
    leave it again before the keypoint (each stretch between crossings inside the object, by its
    winding number); a ray that leaves and enters again (a mug's handle in front of its body)
    is hidden. Only the object's own mesh is asked: other objects in front show in the render.
    """
    blocked = np.zeros(len(points), dtype=bool)
    entry = np.ones(len(points))
    idx = np.flatnonzero(np.ones(len(points), dtype=bool) if asked is None else asked)
    if not len(idx):
        return blocked, entry
    d = points[idx] - eye[None, :]
    lengths = exact.norm(d)
    cross_at = _crossings(eye, d, vertices[faces])
    stretches, owner = [], []
    for n, i in enumerate(idx):
        s = np.sort(cross_at[n][~np.isnan(cross_at[n])])
        s = s[s < 1.0 - DEPTH_TOLERANCE_M / lengths[n]]
        if len(s):  # crossings a micrometre apart are one (an edge shared by two triangles)
            s = s[np.concatenate([[True], np.diff(s) * lengths[n] > 1e-6])]
        if not len(s):
            continue
        if inside[i] <= 0:
            blocked[i] = True
            continue
        entry[i] = s[0]
        ends = np.concatenate([s[1:], [1.0]])
        stretches.append(eye[None, :] + ((s + ends) / 2)[:, None] * d[n][None, :])
        owner += [i] * len(s)
    if stretches:  # every stretch after an entry must be inside the object
        outside = meshes.winding_numbers(np.concatenate(stretches), vertices, faces) <= 0.5
        blocked[np.unique(np.asarray(owner)[outside])] = True
    return blocked, entry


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
                    image_id: int, vertices: np.ndarray, faces: np.ndarray, keypoints: np.ndarray, pose: Pose,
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
    world_v = pose.apply(vertices)
    inside = np.zeros(len(uv)) if keypoint_depths is None else np.asarray(keypoint_depths, dtype=np.float64)
    rot, shift = world_to_camera[:3, :3], world_to_camera[:3, 3]
    eye = -exact.matmul(rot.T, shift)  # the camera centre in the world
    h, w = instances.shape
    asked = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    blocked, entry = own_view(eye, world_kp, inside, world_v, faces, asked)
    vis = keypoint_visibility(uv, z, instance_id, instances, depth, z * entry, blocked)
    if defn.symmetry == "reversible" and len(vis) >= 2 and reads_backwards(uv, vis):
        back = np.arange(len(vis))[::-1]
        uv, world_kp, vis = uv[back], world_kp[back], vis[back]
    origin = np.asarray(pose.position)[None, :]
    pad = num_keypoints - len(vis)
    o_uv, _ = project(origin, K, world_to_camera)
    kps: list[float] = []
    for (u, v), f in zip(uv, vis, strict=True):
        kps += [_r(u), _r(v), int(f)]
    for _ in range(pad):
        kps += [_r(o_uv[0, 0]), _r(o_uv[0, 1]), 0]
    kp3d = np.concatenate([world_kp, np.repeat(origin, pad, axis=0)]).reshape(-1)

    vuv, vz = project(world_v, K, world_to_camera)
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
