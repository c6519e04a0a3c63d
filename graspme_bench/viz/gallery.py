"""`graspme-bench objects show`: instances of object types rendered with the generator's
renderer, with their grasp-manifold keypoints and manifold drawn on top."""

from __future__ import annotations

import colorsys
from collections.abc import Callable

import numpy as np
from PIL import Image

from graspme_bench.objects.extent import size_range
from graspme_bench.objects.instance import sample_instance
from graspme_bench.sim.camera import hemisphere_camera, project
from graspme_bench.sim.physics import Pose, Simulator
from graspme_bench.sim.render import DEFAULT_LIGHT, render
from graspme_bench.specs import ObjectDef
from graspme_bench.viz.draw import draw_manifold, grid, label


def instance_rng(name: str, seed: int, index: int) -> np.random.Generator:
    """The gallery's generator for instance `index` of type `name` (independent of the others)."""
    key = [int.from_bytes(name.encode()[:16].ljust(16, b"\0"), "little"), seed, index]
    return np.random.default_rng(np.random.SeedSequence(key))


def render_instance(sim: Simulator, defn: ObjectDef, rng: np.random.Generator, size: int,
                    hue: float, view_extent: float) -> Image.Image:
    """One instance, dropped in its definition's upright pose onto a grey table and viewed
    from 45 degrees above, with its keypoints and manifold."""
    inst = sample_instance(defn, rng)
    sim.reset()
    sim.add_table(2.0, 2.0, 0.05, (0.82, 0.82, 0.8, 1.0))
    lift = -inst.vertices[:, 2].min() + 0.005
    body = sim.add_object(inst, Pose((0.0, 0.0, lift), (0.0, 0.0, 0.0, 1.0)),
                          (*colorsys.hsv_to_rgb(hue, 0.55, 0.85), 1.0))
    sim.settle([body], max_steps=720, lin_thr=0.005, ang_thr=0.05)
    pose = sim.pose(body)
    lo, hi = sim.aabb(body)
    # The same camera distance for every instance of a type, so their sizes can be compared.
    cam = hemisphere_camera(35.0, 50.0, max(0.16, 2.0 * view_extent), tuple(((lo + hi) / 2).tolist()),
                            40.0, size, 0.01, 5.0)
    frame = render(sim, cam, DEFAULT_LIGHT)
    img = Image.fromarray(frame.rgb)
    uv, _ = project(pose.apply(inst.keypoints), cam.intrinsics(), cam.world_to_camera())
    draw_manifold(img, uv, None, defn.manifold, width=max(2, size // 128))
    return img


def gallery(defs: list[ObjectDef], instances: int = 3, seed: int = 0, size: int = 256,
            progress: Callable[[int], None] | None = None, columns: int | None = None) -> Image.Image:
    """The instances of each type side by side, types in reading order, each cell labelled."""
    cells = []
    with Simulator() as sim:
        for t, defn in enumerate(defs):
            hue = (t * 0.61803) % 1.0
            extent = size_range(defn, samples=8)[1]
            for i in range(instances):
                img = render_instance(sim, defn, instance_rng(defn.name, seed, i), size, hue, extent)
                label(img, f"{defn.name} #{i}")
                cells.append(img)
                if progress:
                    progress(1)
    if columns is None:  # about twice as wide as tall, whole types per row
        per_row = max(1, round((2 * len(defs) / instances) ** 0.5))
        columns = instances * per_row
    return grid(cells, columns=columns)
