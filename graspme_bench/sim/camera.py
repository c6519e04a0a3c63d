"""Pinhole camera geometry shared by the renderer and the annotator.

Conventions (docs/FORMAT.md): world frame z up, metres. `world_to_camera` is the OpenCV
camera frame (x right, y down, z forward), so pixel = K @ X_cam / z in COCO's continuous
coordinates: pixel (col, row) covers [col, col + 1) x [row, row + 1), its centre at
(col + 0.5, row + 0.5). K describes the image as each renderer rasterizes it (PIXEL_SHIFT).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graspme_bench import exact

# OpenGL camera (x right, y up, looking along -z) to OpenCV camera (x right, y down, z forward).
_GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])

# Where a renderer's pixels sit relative to the ideal pinhole whose principal point is the image
# centre, in pixels (x, y). TinyRenderer tests each pixel's coverage at its integer corner, not its
# centre, and flips rows when it reads its buffer out (row r holds screen y = H - 1 - r), so what
# the ideal pinhole puts at (u, v) appears in the image at (u + 0.5, v - 0.5). OpenGL (EGL) samples
# pixel centres. Measured, not assumed: tests/test_pixel_alignment.py compares the visible mask's
# box of isolated objects with their projected mesh.
PIXEL_SHIFT = {"tiny": (0.5, -0.5), "egl": (0.0, 0.0)}


@dataclass(frozen=True)
class Camera:
    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    fov_deg: float  # vertical field of view
    width: int
    height: int
    near: float
    far: float

    def view_gl(self) -> np.ndarray:
        """OpenGL view matrix [4, 4] (world to GL camera), as gluLookAt builds it."""
        eye, target = np.asarray(self.eye, float), np.asarray(self.target, float)
        f = target - eye
        f /= exact.norm(f)
        s = exact.cross(f, np.asarray(self.up, float))
        s /= exact.norm(s)
        u = exact.cross(s, f)
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = s, u, -f
        m[:3, 3] = -exact.matmul(m[:3, :3], eye)
        return m

    def projection_gl(self) -> np.ndarray:
        """OpenGL perspective projection [4, 4] (what pybullet's computeProjectionMatrixFOV gives)."""
        f = 1.0 / math.tan(math.radians(self.fov_deg) / 2)
        a = self.width / self.height
        n, fa = self.near, self.far
        return np.array([[f / a, 0, 0, 0], [0, f, 0, 0],
                         [0, 0, (fa + n) / (n - fa), 2 * fa * n / (n - fa)], [0, 0, -1, 0]])

    def world_to_camera(self) -> np.ndarray:
        """OpenCV extrinsics [4, 4]: X_cam = T @ X_world."""
        return exact.matmul(_GL_TO_CV, self.view_gl())

    def intrinsics(self, renderer: str = "tiny") -> np.ndarray:
        """K [3, 3] in pixels of the image `renderer` makes: square pixels, the principal point
        at the image centre moved by that renderer's PIXEL_SHIFT."""
        fy = (self.height / 2) / math.tan(math.radians(self.fov_deg) / 2)
        dx, dy = PIXEL_SHIFT[renderer]
        return np.array([[fy, 0, self.width / 2 + dx], [0, fy, self.height / 2 + dy], [0, 0, 1.0]])

    def depth_to_metric(self, buffer: np.ndarray) -> np.ndarray:
        """pybullet's non-linear depth buffer to z along the optical axis (metres)."""
        n, f = self.near, self.far
        z = (f - n) * buffer  # f n / (f - (f - n) buffer), the rest in place
        return np.divide(f * n, np.subtract(f, z, out=z), out=z).astype(np.float64, copy=False)


def hemisphere_camera(azimuth_deg: float, elevation_deg: float, distance: float,
                      target: tuple[float, float, float], fov_deg: float, size: int,
                      near: float, far: float) -> Camera:
    """A camera on the hemisphere of radius `distance` around `target`, looking at it."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    t = np.asarray(target, float)
    eye = t + distance * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    return Camera(tuple(eye.tolist()), tuple(t.tolist()), (0.0, 0.0, 1.0), fov_deg, size, size, near, far)


def project(points: np.ndarray, K: np.ndarray, world_to_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points [N, 3] to pixel coordinates [N, 2] and camera depth z [N] (metres)."""
    pts = np.asarray(points, float).reshape(-1, 3)
    cam = exact.transform(pts, world_to_camera[:3, :3], world_to_camera[:3, 3])
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = exact.transform(cam, K)[:, :2] / z[:, None]
    return uv, z
