"""From a manifold in the image to a 3-D gripper pose: sample points along the manifold, lift
them with the depth image and camera, and orient the gripper.

Conventions (docs/GRASPING.md): a grasp point is the visible surface point under the pixel,
moved INWARD (1 cm) further along the view ray, since the closing point lies inside the object,
then centred on the part under it along the closing line (from the depth image alone, which
every method sees), then backed off along the approach if the open gripper would reach below
the table top, then (approaching from above) moved along the closing line to where the depth
image shows room for the fingers and the palm.
The fingers close across the manifold: the closing direction is perpendicular to the manifold's
local image direction, the jaw axis parallel to it. Approach `camera`: along the view ray
(the gripper comes from the camera's side); `top`: straight down, the closing direction
horizontal and perpendicular to the manifold's direction on the table plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from trimesh.transformations import quaternion_from_matrix

from graspme_bench.errors import OptionError
from graspme_bench.grasp.gripper import DEFAULT, GripperSpec
from graspme_bench.sim.camera import project

INWARD = 0.01  # m past the visible surface, along the view ray
TABLE_CLEARANCE = 0.002  # m between the open gripper's lowest corner and the table top
APPROACHES = ("camera", "top")


def sample_line(points: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """n points uniform by arc length along the polyline `points` [k, 2], and the unit
    direction of the segment each lies on. A polyline of no length gives its first point."""
    pts = np.asarray(points, float)
    seg = np.diff(pts, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    total = float(lengths.sum())
    if len(pts) < 2 or total < 1e-9:
        return np.repeat(pts[:1], n, axis=0), np.tile([1.0, 0.0], (n, 1))
    s = rng.uniform(0.0, total, n)
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    idx = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    idx = np.where(lengths[idx] > 0, idx, np.argmax(lengths))  # never a zero-length segment
    t = (s - cum[idx]) / lengths[idx]
    along = pts[idx] + t[:, None] * seg[idx]
    return along, seg[idx] / lengths[idx][:, None]


def _inside(poly: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Even-odd rule: which of points p [m, 2] lie inside polygon poly [k, 2]."""
    x, y = p[:, 0:1], p[:, 1:2]
    a, b = poly, np.roll(poly, -1, axis=0)
    crosses = (a[:, 1] > y) != (b[:, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return ((crosses & (x < xi)).sum(axis=1) % 2) == 1


def sample_surface(points: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """n points uniform inside the closed polygon `points` [k, 2] (rejection from its box; a
    polygon with no area gives points along its outline), each with the polygon's principal
    axis as the manifold direction."""
    pts = np.asarray(points, float)
    centred = pts - pts.mean(axis=0)
    _, vecs = np.linalg.eigh(centred.T @ centred)
    axis = vecs[:, -1]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    got = np.zeros((0, 2))
    for _ in range(50):
        cand = rng.uniform(lo, hi + 1e-9, (max(4 * n, 16), 2))
        got = np.concatenate([got, cand[_inside(pts, cand)]])
        if len(got) >= n:
            return got[:n], np.tile(axis, (n, 1))
    along, _ = sample_line(np.concatenate([pts, pts[:1]]), n - len(got), rng)
    return np.concatenate([got, along])[:n], np.tile(axis, (n, 1))


def sample_manifold(points: np.ndarray, manifold: str, n: int, rng: np.random.Generator):
    if manifold == "surface" and len(points) >= 3:
        return sample_surface(points, n, rng)
    return sample_line(points, n, rng)


def sample_in_image(points: np.ndarray, manifold: str, n: int, rng: np.random.Generator,
                    width: int, height: int, rounds: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Up to n points of the manifold that lie inside the image (the part of it a camera sees;
    a point off the image has nothing under it to grasp), and their directions: drawn as
    sample_manifold draws, in rounds of 4n candidates, the first n inside kept. Fewer (or none)
    when little (or none) of the manifold is in the image."""
    got_p, got_d = np.zeros((0, 2)), np.zeros((0, 2))
    for _ in range(rounds):
        p, d = sample_manifold(points, manifold, 4 * n, rng)
        keep = (p[:, 0] >= 0) & (p[:, 0] < width) & (p[:, 1] >= 0) & (p[:, 1] < height)
        got_p, got_d = np.concatenate([got_p, p[keep]]), np.concatenate([got_d, d[keep]])
        if len(got_p) >= n:
            break
    return got_p[:n], got_d[:n]


def _segment_meets_box(a: np.ndarray, b: np.ndarray, width: float, height: float) -> bool:
    """Does the segment a-b [2] meet the rectangle [0, width] x [0, height]? (Liang-Barsky)"""
    t0, t1, d = 0.0, 1.0, b - a
    for p, q in ((-d[0], a[0]), (d[0], width - a[0]), (-d[1], a[1]), (d[1], height - a[1])):
        if abs(p) < 1e-12:
            if q < 0:
                return False
        elif p < 0:
            t0 = max(t0, q / p)
        else:
            t1 = min(t1, q / p)
    return t0 <= t1


def in_view(points: np.ndarray, manifold: str, width: int, height: int) -> bool:
    """Does any part of the manifold (a polyline, or a closed polygon for `surface`) lie inside
    the image? A manifold wholly outside it shows the camera nothing to grasp."""
    pts = np.asarray(points, float).reshape(-1, 2)
    if len(pts) == 0:
        return False
    inside = (pts[:, 0] >= 0) & (pts[:, 0] <= width) & (pts[:, 1] >= 0) & (pts[:, 1] <= height)
    if inside.any():
        return True
    closed = manifold == "surface" and len(pts) >= 3
    ring = np.concatenate([pts, pts[:1]]) if closed else pts
    if any(_segment_meets_box(a, b, width, height) for a, b in zip(ring[:-1], ring[1:], strict=True)):
        return True
    return bool(closed and _inside(pts, np.array([[width / 2, height / 2]]))[0])  # the image inside it


@dataclass(frozen=True)
class Camera:
    K: np.ndarray  # [3, 3]
    world_to_camera: np.ndarray  # [4, 4]

    @property
    def eye(self) -> np.ndarray:
        R, t = self.world_to_camera[:3, :3], self.world_to_camera[:3, 3]
        return -R.T @ t

    def ray(self, uv: np.ndarray) -> np.ndarray:
        """World directions (unit) of the rays through pixels uv [N, 2]."""
        uv = np.atleast_2d(uv)
        d_cam = np.linalg.solve(self.K, np.column_stack([uv, np.ones(len(uv))]).T).T
        d = d_cam @ self.world_to_camera[:3, :3]  # R^T d for each row
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def lift(self, uv: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """World points at pixels uv [N, 2] with optical-axis depths z [N] (m)."""
        uv = np.atleast_2d(uv)
        rays = np.linalg.solve(self.K, np.column_stack([uv, np.ones(len(uv))]).T).T
        cam = rays * np.asarray(depth_m)[:, None]  # K^-1 (u, v, 1) has z = 1
        R, t = self.world_to_camera[:3, :3], self.world_to_camera[:3, 3]
        return (cam - t) @ R  # R^T (X - t)

    def project(self, X: np.ndarray) -> np.ndarray:
        return project(X, self.K, self.world_to_camera)[0]


def depth_at(depth_m: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """The depth image's value at the pixels containing uv (COCO's continuous coordinates;
    points outside the image take the nearest border pixel)."""
    h, w = depth_m.shape
    cols = np.clip(np.floor(uv[:, 0]).astype(int), 0, w - 1)
    rows = np.clip(np.floor(uv[:, 1]).astype(int), 0, h - 1)
    return depth_m[rows, cols]


@dataclass(frozen=True)
class GraspPose:
    position: np.ndarray  # the closing point, world (m)
    rotation: np.ndarray  # [3, 3], columns: closing (x), jaw (y), approach (z)

    @property
    def quaternion(self) -> np.ndarray:
        """(x, y, z, w), pybullet's order."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        w, x, y, z = quaternion_from_matrix(m)
        return np.array([x, y, z, w])

    @property
    def approach(self) -> np.ndarray:
        return self.rotation[:, 2]

    @property
    def closing(self) -> np.ndarray:
        return self.rotation[:, 0]


def frame(approach: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """Right-handed rotation with z = approach and x = closing made perpendicular to it."""
    z = approach / np.linalg.norm(approach)
    x = closing - z * (closing @ z)
    x = x / np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def clear_of_table(pose: GraspPose, corners: np.ndarray, clearance: float = TABLE_CLEARANCE) -> GraspPose:
    """Back the pose off along its approach until the open gripper's lowest corner is
    `clearance` above the table top (z = 0): a robot knows where its table is, and fingertips
    driven into it are no test of the manifold. Poses already clear, or approaching within
    about 3 degrees of horizontal, are kept."""
    low = float((corners @ pose.rotation.T + pose.position)[:, 2].min())
    down = -pose.approach[2]  # the rise of the closing point per metre backed off
    if low >= clearance or down < 0.05:
        return pose
    return GraspPose(pose.position - pose.approach * (clearance - low) / down, pose.rotation)


def grasp_pose(cam: Camera, uv: np.ndarray, direction: np.ndarray, depth_m: float,
               approach: str = "camera", inward: float = INWARD,
               gripper: GripperSpec | None = None, depth_image: np.ndarray | None = None) -> GraspPose:
    """The gripper pose for a grasp at pixel uv [2] across a manifold of image direction [2].
    With the `depth_image` (m): centred on the part under it; with the `gripper` too: kept clear
    of the table and, approaching from above, its fingers put down where the depth image shows
    free space."""
    pose = _grasp_pose(cam, uv, direction, depth_m, approach, inward)
    opening = (gripper or DEFAULT).opening
    if depth_image is not None:
        pose = centre_on_part(cam, depth_image, pose, opening)
    if gripper is None:
        return pose
    pose = clear_of_table(pose, gripper.corners())
    if depth_image is None:
        return pose
    return raise_palm(cam, depth_image, free_fingers(cam, depth_image, pose, gripper), gripper)


CENTRE_STEP = 0.002  # m between the points probed along the closing line
MIN_HEIGHT = 0.004  # m above the table top: what is lower is table
MAX_JUMP = 0.02  # m of height between neighbouring probes: more is the edge of the part


def centre_on_part(cam: Camera, depth_image: np.ndarray, pose: GraspPose, opening: float) -> GraspPose:
    """Move the closing point along the closing line to the middle of the part under it, as a
    robot centres its fingers on what it sees: probe the line every 2 mm over the opening, take
    the visible surface point behind each probe from the depth image, and keep the run of probes
    around the closing point whose surface stands above the table without a jump (the part);
    the middle of those surface points' extent along the closing line becomes the closing
    point. Uses nothing but the depth image and the camera: the same for every method.
    Unchanged when the point itself has no part behind it."""
    h, w = depth_image.shape
    s = np.arange(-opening / 2, opening / 2 + 1e-9, CENTRE_STEP)
    probes = pose.position + s[:, None] * pose.closing
    uv = cam.project(probes)
    seen = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    z = depth_at(depth_image, np.where(seen[:, None], uv, 0.0))
    surface = cam.lift(uv, z)
    height = surface[:, 2]
    part = seen & (height > MIN_HEIGHT)
    i0 = int(np.argmin(np.abs(s)))
    if not part[i0]:
        return pose
    lo = hi = i0
    while lo > 0 and part[lo - 1] and abs(height[lo - 1] - height[lo]) < MAX_JUMP:
        lo -= 1
    while hi < len(s) - 1 and part[hi + 1] and abs(height[hi + 1] - height[hi]) < MAX_JUMP:
        hi += 1
    along = (surface[lo:hi + 1] - pose.position) @ pose.closing  # the part's extent on the line
    return GraspPose(pose.position + 0.5 * (along.min() + along.max()) * pose.closing, pose.rotation)


def _grasp_pose(cam: Camera, uv: np.ndarray, direction: np.ndarray, depth_m: float, approach: str,
                inward: float) -> GraspPose:
    surface = cam.lift(uv[None], np.array([depth_m]))[0]
    ray = cam.ray(uv[None])[0]
    point = surface + inward * ray
    # The image line through uv along `direction` back-projects to a plane through the camera
    # centre; its normal is perpendicular to the manifold and (for `camera`) to the approach.
    r2 = cam.ray((uv + direction)[None])[0]
    normal = np.cross(ray, r2)
    if np.linalg.norm(normal) < 1e-12:
        normal = np.cross(ray, [0.0, 0.0, 1.0])
    if approach == "camera":
        return GraspPose(point, frame(ray, normal))
    if approach == "top":
        down = np.array([0.0, 0.0, -1.0])
        along = np.cross(normal, down)  # the manifold's direction on a horizontal plane
        if np.linalg.norm(along) < 1e-9:
            along = np.array([1.0, 0.0, 0.0])
        return GraspPose(point, frame(down, np.cross(down, along)))
    raise OptionError(f"unknown approach {approach!r}; known: {', '.join(APPROACHES)}")


FREE_MARGIN = 0.003  # m around a finger's footprint (outward and along the jaw) that must be free
MAX_SHIFT = 0.03  # m the fingers may move along the closing line to come down in free space


def _seen_around(cam: Camera, depth_image: np.ndarray, pose: GraspPose, reach_x: float, reach_y: float):
    """The visible surface points in the image window that can show anything within reach_x
    along the closing line and reach_y along the jaw of the closing point, in the gripper's
    frame: (along the closing line, along the jaw, below the closing point along the approach)."""
    x_axis, y_axis = pose.closing, pose.rotation[:, 1]
    box = np.array([pose.position + a * x_axis + b * y_axis + np.array([0.0, 0.0, z])
                    for a in (-reach_x, reach_x) for b in (-reach_y, reach_y) for z in (-0.02, 0.3)])
    uv = cam.project(box)
    h, wd = depth_image.shape
    u0, v0 = np.clip(np.floor(uv.min(axis=0)).astype(int), 0, [wd - 1, h - 1])
    u1, v1 = np.clip(np.ceil(uv.max(axis=0)).astype(int), 0, [wd - 1, h - 1])
    vv, uu = np.mgrid[v0:v1 + 1, u0:u1 + 1]
    pix = np.column_stack([uu.ravel() + 0.5, vv.ravel() + 0.5])
    d = cam.lift(pix, depth_image[vv.ravel(), uu.ravel()]) - pose.position
    return d @ x_axis, d @ y_axis, d @ pose.approach


MAX_RAISE = 0.03  # m the grasp may rise so that the palm stays above what is under it


def raise_palm(cam: Camera, depth_image: np.ndarray, pose: GraspPose, gripper: GripperSpec) -> GraspPose:
    """Approaching from above, raise the grasp along the approach by the least amount (at most
    MAX_RAISE) that keeps the palm's underside FREE_MARGIN above every surface the depth image
    shows under the palm: a robot does not drive its palm into a rim it sees (an upright mug's,
    whose inside floor is what lies under the manifold's middle). Unchanged when nothing is under
    the palm, when more than MAX_RAISE would be needed, or when the approach is not straight down."""
    if pose.approach[2] > -0.99:
        return pose
    px, py, _ = gripper.palm_size
    x, y, below = _seen_around(cam, depth_image, pose, px / 2 + FREE_MARGIN, py / 2 + FREE_MARGIN)
    under = (np.abs(x) <= px / 2 + FREE_MARGIN) & (np.abs(y) <= py / 2 + FREE_MARGIN)
    if not under.any():
        return pose
    underside = gripper.tip_beyond - gripper.finger_length  # along the approach, from the closing point
    rise = underside + FREE_MARGIN - float(below[under].min())
    if rise <= 0 or rise > MAX_RAISE:
        return pose
    return GraspPose(pose.position - rise * pose.approach, pose.rotation)


def free_fingers(cam: Camera, depth_image: np.ndarray, pose: GraspPose, gripper: GripperSpec) -> GraspPose:
    """Approaching from above, move the closing point along the closing line by the least amount
    (in CENTRE_STEP steps, at most MAX_SHIFT) that puts both open fingers' footprints where the
    depth image shows no surface above the fingertips, and the palm's none above its underside: a
    robot lowers its fingers into the free space it sees beside the part, not onto a neighbour or
    the part's own rim. The depth image and
    camera only, the same for every method. Unchanged when already free, when no free place is
    that near, or when the approach is not straight down."""
    if pose.approach[2] > -0.99:
        return pose
    half, t, w = gripper.opening / 2, gripper.finger_thickness, gripper.finger_width
    x, y, below = _seen_around(cam, depth_image, pose, half + t + FREE_MARGIN + MAX_SHIFT, w)
    # what stands above the fingertips in the fingers' band along the jaw, and above the palm's
    # underside in the palm's band
    px, py, _ = gripper.palm_size
    by_finger = np.sort(x[(np.abs(y) <= w / 2 + FREE_MARGIN) & (below < gripper.tip_beyond)])
    by_palm = np.sort(x[(np.abs(y) <= py / 2 + FREE_MARGIN)
                        & (below < gripper.tip_beyond - gripper.finger_length)])

    def hits(seen: np.ndarray, lo: float, hi: float) -> bool:
        return bool(np.searchsorted(seen, hi, "right") > np.searchsorted(seen, lo, "left"))

    steps = np.arange(0.0, MAX_SHIFT + 1e-9, CENTRE_STEP)
    for o in (v for k in steps for v in ((k,) if k == 0 else (k, -k))):
        if (not hits(by_finger, o - half - t - FREE_MARGIN, o - half)
                and not hits(by_finger, o + half, o + half + t + FREE_MARGIN)
                and not hits(by_palm, o - px / 2 - FREE_MARGIN, o + px / 2 + FREE_MARGIN)):
            return pose if o == 0 else GraspPose(pose.position + o * pose.closing, pose.rotation)
    return pose
