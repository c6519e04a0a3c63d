"""A scene as plain data, sampled from its own generator (pure: no pybullet here).

The draws happen in a fixed order (table, camera, light, objects), so the same generator
state gives the same scene on every machine.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass

import numpy as np

from graspme_bench.objects.instance import ObjectInstance, build_instance, sample_params
from graspme_bench.sim.camera import Camera, hemisphere_camera
from graspme_bench.sim.render import Light
from graspme_bench.specs import ObjectDef, SceneSpec


@dataclass(frozen=True)
class PlacedObject:
    type: str
    params: dict[str, float]
    rgba: tuple[float, float, float, float]
    position: tuple[float, float, float]  # drop position of the object frame (m)
    orientation: tuple[float, float, float, float]  # quaternion x, y, z, w


@dataclass(frozen=True)
class ScenePlan:
    table_size: float
    table_thickness: float
    table_rgba: tuple[float, float, float, float]
    camera: Camera
    light: Light
    objects: tuple[PlacedObject, ...]


def _u(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(rng.uniform(r[0], r[1]))


def _color(rng: np.random.Generator, s: tuple[float, float], v: tuple[float, float]) -> tuple:
    h = float(rng.random())
    return (*colorsys.hsv_to_rgb(h, _u(rng, s), _u(rng, v)), 1.0)


def random_quaternion(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """Uniform over rotations (Shoemake)."""
    u1, u2, u3 = (float(x) for x in rng.random(3))
    a, b = math.sqrt(1 - u1), math.sqrt(u1)
    return (a * math.sin(2 * math.pi * u2), a * math.cos(2 * math.pi * u2),
            b * math.sin(2 * math.pi * u3), b * math.cos(2 * math.pi * u3))


def sample_scene(spec: SceneSpec, objects: list[ObjectDef], image_size: int,
                 rng: np.random.Generator) -> tuple[ScenePlan, list[ObjectInstance]]:
    """Draw one scene: table, camera on the hemisphere, one light, and the objects to drop.
    Also returns the objects' built instances (a function of the plan), so they are built once."""
    table_size = _u(rng, spec.table_size)
    table_rgba = _color(rng, (0.0, 0.5), (0.35, 0.9))

    az, el = _u(rng, spec.camera_azimuth), _u(rng, spec.camera_elevation)
    dist, fov = _u(rng, spec.camera_distance), _u(rng, spec.camera_fov)
    jr, ja = spec.target_jitter * math.sqrt(float(rng.random())), 2 * math.pi * float(rng.random())
    target = (jr * math.cos(ja), jr * math.sin(ja), 0.0)
    camera = hemisphere_camera(az, el, dist, target, fov, image_size, spec.near, spec.far)

    laz, lel = math.radians(_u(rng, (0.0, 360.0))), math.radians(_u(rng, spec.light_elevation))
    light = Light(
        direction=(math.cos(lel) * math.cos(laz), math.cos(lel) * math.sin(laz), math.sin(lel)),
        color=tuple(_u(rng, spec.light_color) for _ in range(3)),
        distance=_u(rng, spec.light_distance), ambient=_u(rng, spec.light_ambient),
        diffuse=_u(rng, spec.light_diffuse), specular=_u(rng, spec.light_specular),
        shadows=spec.shadows)

    lo, hi = spec.objects_per_scene
    n = int(rng.integers(lo, hi + 1))
    placed, spheres, instances = [], [], []
    for _ in range(n):
        defn = objects[int(rng.integers(len(objects)))]
        params = sample_params(defn, rng)
        rgba = _color(rng, (0.3, 1.0), (0.3, 1.0))
        half = spec.drop_area / 2
        x, y = _u(rng, (-half, half)), _u(rng, (-half, half))
        z = _u(rng, spec.drop_height)
        # Raise the object until its bounding sphere clears those dropped before it, so no two
        # start inside each other (which would make pybullet push them apart violently).
        inst = build_instance(defn, params)
        instances.append(inst)
        radius = float(np.linalg.norm(inst.vertices, axis=1).max())
        for _ in range(len(spheres) + 1):  # raising past one sphere may meet another
            z0 = z
            for (px, py, pz), pr in spheres:
                gap = (radius + pr + spec.drop_spacing) ** 2 - (x - px) ** 2 - (y - py) ** 2
                if gap > 0 and (z - pz) ** 2 < gap:
                    z = pz + math.sqrt(gap)
            if z == z0:
                break
        spheres.append(((x, y, z), radius))
        placed.append(PlacedObject(defn.name, params, rgba, (x, y, z), random_quaternion(rng)))
    plan = ScenePlan(table_size, spec.table_thickness, table_rgba, camera, light, tuple(placed))
    return plan, instances
