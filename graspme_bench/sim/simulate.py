"""Drop a scene's objects onto the table and let them come to rest; re-draw scenes that fail.

A scene fails when an object leaves the table or the objects do not settle within the step
cap. It is then drawn again from the same generator (its stream simply continues), so the
outcome is still a function of the scene's seed alone; the number of attempts is recorded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspme_bench.errors import GraspmeError
from graspme_bench.objects.instance import ObjectInstance, build_instance
from graspme_bench.sim.physics import Pose, Simulator
from graspme_bench.sim.scene import ScenePlan, sample_scene
from graspme_bench.specs import ObjectDef, SceneSpec


@dataclass
class SimulatedScene:
    plan: ScenePlan
    instances: list[ObjectInstance]
    bodies: list[int]
    poses: list[Pose]  # resting poses of the object frames
    attempts: int
    settle_steps: int


def _on_table(inst: ObjectInstance, pose: Pose, half: float) -> bool:
    world = pose.apply(inst.vertices)
    centre = world.mean(axis=0)
    return bool(abs(centre[0]) < half and abs(centre[1]) < half and world[:, 2].min() > -0.01)


def build(sim: Simulator, plan: ScenePlan, defs: dict[str, ObjectDef],
          instances: list[ObjectInstance] | None = None) -> tuple[list, list]:
    """Reset the simulator and add the plan's table and objects at their drop poses."""
    sim.reset()
    sim.add_table(plan.table_size, plan.table_size, plan.table_thickness, plan.table_rgba)
    if instances is None:
        instances = [build_instance(defs[o.type], o.params) for o in plan.objects]
    bodies = [sim.add_object(inst, Pose(o.position, o.orientation), o.rgba)
              for o, inst in zip(plan.objects, instances, strict=True)]
    return instances, bodies


def simulate_scene(sim: Simulator, spec: SceneSpec, objects: list[ObjectDef], image_size: int,
                   rng: np.random.Generator) -> SimulatedScene:
    defs = {d.name: d for d in objects}
    for attempt in range(1, spec.max_redraws + 1):
        plan, instances = sample_scene(spec, objects, image_size, rng)
        instances, bodies = build(sim, plan, defs, instances)
        settled, steps = sim.settle(bodies, spec.max_settle_steps, spec.settle_linear_velocity,
                                    spec.settle_angular_velocity)
        poses = [sim.pose(b) for b in bodies]
        half = plan.table_size / 2 - 0.005
        if settled and all(_on_table(i, p, half) for i, p in zip(instances, poses, strict=True)):
            return SimulatedScene(plan, instances, bodies, poses, attempt, steps)
    raise GraspmeError(f"scene did not settle on the table in {spec.max_redraws} draws")
