"""Rendering with pybullet's TinyRenderer (CPU, deterministic: the canonical renderer)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspme_bench.sim.bullet import pb
from graspme_bench.sim.camera import Camera
from graspme_bench.sim.physics import Simulator


@dataclass(frozen=True)
class Light:
    direction: tuple[float, float, float]  # towards the light, world frame
    color: tuple[float, float, float]
    distance: float
    ambient: float
    diffuse: float
    specular: float
    shadows: bool


DEFAULT_LIGHT = Light((0.4, 0.3, 1.0), (1.0, 1.0, 1.0), 2.0, 0.55, 0.55, 0.2, True)


@dataclass(frozen=True)
class Frame:
    rgb: np.ndarray  # [H, W, 3] uint8
    depth: np.ndarray  # [H, W] float64, metres along the optical axis
    segmentation: np.ndarray  # [H, W] int32, pybullet body id, -1 for background


def render(sim: Simulator, camera: Camera, light: Light = DEFAULT_LIGHT) -> Frame:
    w, h, rgba, depth, seg = pb.getCameraImage(
        camera.width, camera.height,
        viewMatrix=camera.view_gl().T.reshape(-1).tolist(),  # pybullet wants column-major
        projectionMatrix=camera.projection_gl().T.reshape(-1).tolist(),
        lightDirection=list(light.direction), lightColor=list(light.color),
        lightDistance=light.distance, shadow=int(light.shadows),
        lightAmbientCoeff=light.ambient, lightDiffuseCoeff=light.diffuse,
        lightSpecularCoeff=light.specular,
        renderer=pb.ER_BULLET_HARDWARE_OPENGL if sim.renderer == "egl" else pb.ER_TINY_RENDERER,
        physicsClientId=sim.client)
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()
    depth = camera.depth_to_metric(np.asarray(depth, dtype=np.float64).reshape(h, w))
    seg = np.asarray(seg, dtype=np.int32).reshape(h, w)
    return Frame(rgb, depth, seg)
