"""A grasp trial in a scene rebuilt from the dataset's index, exactly as it was rendered.

Every trial starts in a fresh world: the simulation is reset and the scene (table, objects at
their recorded resting poses, the gripper parked far above) built again, in the same order, so
a trial's outcome does not depend on which trials ran before it in the process. (pybullet's
saveState/restoreState is not enough: it restores bodies and joints but not the broadphase's
pair cache or the solver's warm-start, and measured on Complex 29 of 55 ground-truth trials
differed between running a scene's trials forwards and backwards. A rebuild costs about 35 ms
against about 290 ms for the trial.)

A trial: sweep the open gripper from 10 cm before the grasp pose to it along the approach
direction (kinematically, 21 poses; any overlap with the table or an object > 0.5 mm is a
collision and the trial fails), close the fingers with the bounded force for 0.4 s, lift
10 cm in 0.5 s and hold for 1 s. Held: the target rose at least 5 cm and still touches the
gripper.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspme_bench.dataset.layout import OBJECTS_INDEX
from graspme_bench.dataset.writer import read_index
from graspme_bench.grasp.geometry import GraspPose
from graspme_bench.grasp.gripper import DEFAULT, Gripper, GripperSpec
from graspme_bench.objects.catalog import default_catalog
from graspme_bench.objects.instance import ObjectInstance, build_instance
from graspme_bench.sim.bullet import pb
from graspme_bench.sim.physics import TIME_STEP, Pose, Simulator

PRE_GRASP = 0.10  # m before the grasp pose, along the approach
APPROACH_POSES = 21
CLOSE_S, LIFT_S, HOLD_S = 0.4, 0.5, 1.0
LIFT = 0.10  # m
HELD_RISE = 0.05  # m the target must have risen
TABLE_THICKNESS = 0.05  # only the top face (z = 0) matters


@dataclass(frozen=True)
class SceneObject:
    instance_id: int
    instance: ObjectInstance
    pose: Pose


@dataclass(frozen=True)
class Outcome:
    held: bool
    collided: bool  # on the approach
    rise: float  # m the target's origin rose

    def to_dict(self) -> dict:
        return {"held": self.held, "collided": self.collided, "rise": round(self.rise, 4)}


def scene_objects(subset_dir: Path, scenes: set[int] | None = None
                  ) -> tuple[dict[int, float], dict[int, list[SceneObject]]]:
    """Per scene index (of `scenes`, default all): the table size, and the objects as the index
    records them (their meshes built only for those scenes)."""
    subset_dir = Path(subset_dir)
    cat = default_catalog()
    tables = {s["index"]: s["table_size"] for s in read_index(subset_dir)}
    objects: dict[int, list[SceneObject]] = {}
    for o in read_index(subset_dir, OBJECTS_INDEX):
        if scenes is not None and o["scene_index"] not in scenes:
            continue
        inst = build_instance(cat[o["type"]], json.loads(o["params"]))
        objects.setdefault(o["scene_index"], []).append(
            SceneObject(o["instance_id"], inst, Pose(tuple(o["position"]), tuple(o["orientation"]))))
    return tables, objects


class GraspScene:
    """One scene in its own pybullet client, ready for trials."""

    def __init__(self, table_size: float, objects: list[SceneObject], spec: GripperSpec = DEFAULT,
                 sim: Simulator | None = None):
        self.sim = sim or Simulator(renderer="none")
        self._own = sim is None
        self.table_size, self.objects, self.spec = table_size, list(objects), spec

    def _build(self) -> None:
        """A fresh world with the scene in it: nothing survives from an earlier trial."""
        self.sim.reset()
        grey = (0.5, 0.5, 0.5, 1.0)
        self.table = self.sim.add_table(self.table_size, self.table_size, TABLE_THICKNESS, grey)
        self.bodies = {o.instance_id: self.sim.add_object(o.instance, o.pose, grey) for o in self.objects}
        self.gripper = Gripper(self.sim.client, self.spec)
        self.sim.step(24)  # let the contacts of the re-created bodies form

    def close(self) -> None:
        if self._own:
            self.sim.close()

    def __enter__(self) -> GraspScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def trial(self, instance_id: int, grasp: GraspPose) -> Outcome:
        self._build()
        target = self.bodies[instance_id]
        rises = execute(self.sim, self.gripper, grasp, [self.table, *self.bodies.values()], [target])
        if rises is None:
            return Outcome(False, True, 0.0)
        rise = rises[0]
        return Outcome(bool(rise >= HELD_RISE and self.gripper.touches(target)), False, float(rise))


def execute(sim: Simulator, g: Gripper, grasp: GraspPose, obstacles: list[int],
            watched: list[int]) -> list[float] | None:
    """One grasp in the world as it stands: the approach swept (None if the gripper meets any of
    `obstacles` on it), then close, lift and hold; how far each of `watched` rose meanwhile (m).
    The grasp track's trial and the clutter loop's attempt are this, so they grasp alike."""
    q = grasp.quaternion
    for s in np.linspace(1.0, 0.0, APPROACH_POSES):
        g.place(grasp.position - grasp.approach * PRE_GRASP * s, q)
        if any(g.penetrates(b) for b in obstacles):
            return None
    z0 = [_height(sim, b) for b in watched]
    g.close()
    sim.step(round(CLOSE_S / TIME_STEP))
    n = round(LIFT_S / TIME_STEP)
    for i in range(1, n + 1):
        g.hold(grasp.position + np.array([0.0, 0.0, LIFT * i / n]), q)
        sim.step()
    sim.step(round(HOLD_S / TIME_STEP))
    return [_height(sim, b) - z for b, z in zip(watched, z0, strict=True)]


def _height(sim: Simulator, body: int) -> float:
    return float(pb.getBasePositionAndOrientation(body, physicsClientId=sim.client)[0][2])
