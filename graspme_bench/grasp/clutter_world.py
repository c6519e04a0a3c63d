"""One scene of the clutter loop as it stands: its objects where they came to rest, seen by the
scene's own camera under its own light, and grasped.

The state of a scene is plain data: the objects still on the table, each with its pose (stored
to GEOMETRY_DECIMALS, as the index stores poses). Every step starts from that data in a fresh
world (trial.py: no contact history or solver warm start carries over), so a step is a function
of the state and the grasp alone:
- `observe`: the world built as generation builds a scene for its render (the table, then the
  objects in their index order, at their poses, no stepping), rendered with the recorded camera
  and light; the image, its depth (in the PNG's 0.1 mm steps) and its ground truth (annotated
  as generation annotates). The first observation of a scene is the dataset's image;
- `attempt`: the gripper added and the grasp executed (trial.execute); every object that rose
  at least 5 cm and touches the gripper is held and taken away; the gripper is removed, the
  rest settle (at most 2 s) and their poses are read. An object whose centre left the table,
  or that fell below its top, has fallen and is taken away too. An approach that collides
  changes nothing (a robot stops), nor does a grasp with nothing under its pixel.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from graspme_bench.annotate import annotate_object
from graspme_bench.baselines.observation import Observation
from graspme_bench.generate.scene import DEPTH_SCALE_MM, MAX_OBJECTS, fixed
from graspme_bench.grasp.geometry import GraspPose
from graspme_bench.grasp.gripper import DEFAULT, Gripper
from graspme_bench.grasp.trial import HELD_RISE, execute
from graspme_bench.objects.instance import ObjectInstance
from graspme_bench.sim.bullet import pb
from graspme_bench.sim.camera import Camera
from graspme_bench.sim.physics import Pose, Simulator
from graspme_bench.sim.render import Light, render
from graspme_bench.sim.simulate import on_table
from graspme_bench.specs import ObjectDef

SETTLE_MAX_STEPS = 480  # 2 s for what is left to come to rest after a grasp
CONTACT_STEPS = 24  # as trial.py: the contacts of the re-created bodies form before a grasp


@dataclass(frozen=True)
class Piece:
    """One object of the scene: what it is and where it lies now."""

    instance_id: int  # its number in the scene (object index + 1; the segmentation's value)
    type: str
    category_id: int
    instance: ObjectInstance
    rgba: tuple[float, float, float, float]
    pose: Pose


@dataclass(frozen=True)
class Stage:
    """What does not change while a scene is cleared: table, camera, light, the object types."""

    image: dict  # the COCO image entry
    camera: Camera
    light: Light
    table_size: float
    table_thickness: float
    table_rgba: tuple[float, float, float, float]
    defs: dict[str, ObjectDef]
    categories: tuple[dict, ...]
    num_keypoints: int
    settle: tuple[float, float]  # the split's at-rest speeds (m/s, rad/s)


@dataclass(frozen=True)
class Result:
    held: tuple[int, ...]  # instance ids taken up and away
    fell: tuple[int, ...]  # instance ids that left the table
    collided: bool
    pieces: tuple[Piece, ...]  # what is on the table after it


def stage_of(image: dict, scene_row: dict, defs: dict[str, ObjectDef], categories: list[dict],
             num_keypoints: int, scene_spec) -> Stage:
    size = int(image["width"])
    cam = Camera(tuple(scene_row["camera_eye"]), tuple(scene_row["camera_target"]), (0.0, 0.0, 1.0),
                 float(scene_row["fov_y"]), size, int(image["height"]), float(scene_row["near"]),
                 float(scene_row["far"]))
    light = Light(tuple(scene_row["light_direction"]), tuple(scene_row["light_color"]),
                  float(scene_row["light_distance"]), float(scene_row["light_ambient"]),
                  float(scene_row["light_diffuse"]), float(scene_row["light_specular"]),
                  bool(scene_row["shadows"]))
    return Stage(image, cam, light, float(scene_row["table_size"]), scene_spec.table_thickness,
                 tuple(scene_row["table_rgba"]), defs, tuple(categories), num_keypoints,
                 (scene_spec.settle_linear_velocity, scene_spec.settle_angular_velocity))


def _build(sim: Simulator, stage: Stage, pieces: tuple[Piece, ...]) -> tuple[int, dict[int, int]]:
    """A fresh world: the table, then the objects in their order. (table body, {instance: body})."""
    sim.reset()
    table = sim.add_table(stage.table_size, stage.table_size, stage.table_thickness, stage.table_rgba)
    return table, {p.instance_id: sim.add_object(p.instance, p.pose, p.rgba) for p in pieces}


def observe(sim: Simulator, stage: Stage, pieces: tuple[Piece, ...], scene_index: int,
            attempt: int) -> tuple[Observation, np.ndarray]:
    """The scene's image now, and its instance map (instance ids; 0 = table or background)."""
    _, bodies = _build(sim, stage, pieces)
    frame = render(sim, stage.camera, stage.light)
    inst = np.zeros(frame.segmentation.shape, dtype=np.uint8)
    for iid, body in bodies.items():
        inst[frame.segmentation == body] = iid
    K, T = np.asarray(stage.image["K"], float), np.asarray(stage.image["world_to_camera"], float)
    cols = np.asfortranarray(inst)
    cat_of = {c["name"]: c["id"] for c in stage.categories}
    truth = []
    img_id = int(stage.image["id"])
    for p in pieces:
        oi = p.instance
        ann = annotate_object(
            defn=stage.defs[p.type], category_id=cat_of[p.type], instance_id=p.instance_id,
            ann_id=img_id * (MAX_OBJECTS + 1) + p.instance_id, image_id=img_id, vertices=oi.vertices,
            faces=oi.faces, keypoints=oi.keypoints, pose=p.pose, K=K, world_to_camera=T, instances=cols,
            depth=frame.depth, num_keypoints=stage.num_keypoints, keypoint_depths=oi.keypoint_depths)
        if ann is not None:
            truth.append(ann)
    # the depth as the dataset's PNG holds it: what a method reading the files would see
    units = np.clip(np.rint(frame.depth * 1000.0 / DEPTH_SCALE_MM), 0, 65535)
    depth = units * DEPTH_SCALE_MM / 1000.0
    obs = Observation(scene_index, attempt, dict(stage.image), frame.rgb, depth, tuple(truth),
                      stage.categories)
    return obs, inst


def attempt(sim: Simulator, stage: Stage, pieces: tuple[Piece, ...], grasp: GraspPose) -> Result:
    """Execute `grasp` on the scene as `pieces` describe it (see the module's docstring)."""
    table, bodies = _build(sim, stage, pieces)
    gripper = Gripper(sim.client, DEFAULT)
    sim.step(CONTACT_STEPS)
    ids = [p.instance_id for p in pieces]
    rises = execute(sim, gripper, grasp, [table, *bodies.values()], [bodies[i] for i in ids])
    if rises is None:
        return Result((), (), True, pieces)
    held = tuple(i for i, r in zip(ids, rises, strict=True)
                 if r >= HELD_RISE and gripper.touches(bodies[i]))
    for i in held:
        pb.removeBody(bodies[i], physicsClientId=sim.client)
    pb.removeConstraint(gripper.constraint, physicsClientId=sim.client)
    pb.removeBody(gripper.body, physicsClientId=sim.client)
    left = [p for p in pieces if p.instance_id not in held]
    if left:
        sim.settle_still([bodies[p.instance_id] for p in left], SETTLE_MAX_STEPS, *stage.settle)
    half = stage.table_size / 2 - 0.005
    after, fell = [], []
    for p in left:
        now = sim.pose(bodies[p.instance_id])
        pose = Pose(tuple(fixed(list(now.position))), tuple(fixed(list(now.orientation))))
        if on_table(p.instance, pose, half):
            after.append(replace(p, pose=pose))
        else:
            fell.append(p.instance_id)
    return Result(held, tuple(fell), False, tuple(after))
