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
    # Where it is put down (m): its centre of mass over (x, y), falling z onto what is under it.
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]  # quaternion x, y, z, w, before it is tipped
    # onto the face it rests on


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
    """Draw one scene: table, camera on the hemisphere, one light, and the objects to put down.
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
    placed, instances = [], []
    half = spec.drop_area / 2
    for _ in range(n):
        defn = objects[int(rng.integers(len(objects)))]
        params = sample_params(defn, rng)
        rgba = _color(rng, (0.3, 1.0), (0.3, 1.0))
        x, y = _u(rng, (-half, half)), _u(rng, (-half, half))
        fall = _u(rng, spec.drop_height)
        instances.append(build_instance(defn, params))
        placed.append(PlacedObject(defn.name, params, rgba, (x, y, fall), random_quaternion(rng)))
    plan = ScenePlan(table_size, spec.table_thickness, table_rgba, camera, light, tuple(placed))
    return plan, instances
