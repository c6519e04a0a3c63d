"""Put a scene's objects down on the table and let them come to rest; re-draw scenes that fail.

Each object in turn is tipped, from its sampled orientation, onto the face of its hull it can
rest on (sim/resting.py) and put down there on the table, its centre of mass over its sampled
point. One that would meet an object put down before it is dropped from its drop height onto
that object when its centre of mass is over it (the objects under it held still while it
lands), else slid aside until it clears them. The physics then runs until the scene is at rest
and proved so: built from its poses alone (no velocities, no contact history, as grasp-eval and
anyone reading the index builds it), no object may move more than the proof's tolerance within
the proof's window (0.1 s for objects alone on the table, 0.3 s with piles: _come_to_rest). A
scene of objects put down on the table is such a build already; one with a drop is settled
first and then built again.

A scene fails when an object leaves the table or the objects do not settle within the step
cap. It is then drawn again from the same generator (its stream simply continues), so the
outcome is still a function of the scene's seed alone; the number of attempts is recorded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graspme_bench import exact
from graspme_bench.errors import GraspmeError
from graspme_bench.objects.instance import ObjectInstance
from graspme_bench.sim.physics import Pose, Simulator
from graspme_bench.sim.resting import quaternion, resting_rotation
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


def on_table(inst: ObjectInstance, pose: Pose, half: float) -> bool:
    world = pose.apply(inst.vertices)
    centre = world.mean(axis=0)
    return bool(abs(centre[0]) < half and abs(centre[1]) < half and world[:, 2].min() > -0.01)


# Sliding aside: coarse steps until clear, then halving back towards the neighbour, so an
# object slid aside ends up within SLIDE_STEP_M / 2**SLIDE_HALVINGS of its spacing.
SLIDE_STEP_M = 0.01
SLIDE_HALVINGS = 3
# Gaps are only measured this far: further than that a lift just moves by this much again
# (pybullet's closest-point query costs more the further it has to look).
LIFT_REACH_M = 0.01
# A stacked object has this many steps (0.25 s) to come to rest on the objects under it (held
# still); one that does not (it slides or rolls off) is slid aside on the table instead, which
# costs a fraction of letting a pile find its rest.
STACK_STEPS = 60


def _resting_pose(inst: ObjectInstance, x: float, y: float, orientation: tuple) -> Pose:
    """The object tipped onto its resting face, its centre of mass over (x, y), its lowest
    point at z = 0."""
    points = np.concatenate(inst.pieces)
    rot = resting_rotation(points, inst.inertial_origin, Pose((0.0, 0.0, 0.0), orientation).matrix()[:3, :3])
    origin = np.array([x, y, 0.0]) - exact.matmul(rot, inst.inertial_origin)
    origin[2] -= float(exact.transform(points, rot)[:, 2].min())
    return Pose(tuple(origin.tolist()), quaternion(rot))


def _shifted(pose: Pose, dx: float = 0.0, dy: float = 0.0, dz: float = 0.0) -> Pose:
    x, y, z = pose.position
    return Pose((x + dx, y + dy, z + dz), pose.orientation)


def _lift(sim: Simulator, body: int, pose: Pose, under: list[int], height: float) -> Pose:
    """Raise (or lower) the body until its gap to the nearest of `under` is `height`."""
    for _ in range(8):  # the gap is not always vertical: a few corrections
        gap = sim.clearance(body, under, reach=LIFT_REACH_M)
        if abs(gap - height) < 1e-4:
            break
        pose = _shifted(pose, dz=height - gap)
        sim.place(body, pose)
    return pose


def _slide_aside(sim: Simulator, body: int, pose: Pose, others: list[int], spacing: float) -> Pose:
    """Slide the body horizontally, away from the objects it meets, until it clears them all by
    `spacing`; then back towards them as far as that still holds."""
    centres = np.array([sim.pose(o).position for o in others])[:, :2]
    away = np.asarray(pose.position[:2]) - centres.mean(axis=0)
    norm = float(exact.norm(away))
    away = away / norm if norm > 1e-9 else np.array([1.0, 0.0])
    start, hi = pose, 0.0
    while sim.clearance(body, others, reach=2 * spacing) < spacing and hi < 1.0:
        hi += SLIDE_STEP_M
        sim.place(body, _shifted(start, *(hi * away)))
    lo = max(hi - SLIDE_STEP_M, 0.0)
    for _ in range(SLIDE_HALVINGS if hi > 0 else 0):
        mid = 0.5 * (lo + hi)
        sim.place(body, _shifted(start, *(mid * away)))
        if sim.clearance(body, others, reach=2 * spacing) < spacing:
            lo = mid
        else:
            hi = mid
    pose = _shifted(start, *(hi * away))
    sim.place(body, pose)
    return pose


def put_down(sim: Simulator, spec: SceneSpec, plan: ScenePlan, instances: list[ObjectInstance],
             resting: list[Pose], stack: bool = True) -> tuple[list[int], int]:
    """Reset the simulator, add the table and put the objects down one by one (module
    docstring; `resting`: each object's pose tipped onto its resting face; `stack` False: none
    is dropped onto another, all are slid aside). Returns the bodies and how many objects were
    dropped onto others."""
    table = _bare_table(sim, plan)
    bodies: list[int] = []
    stacked = 0
    for o, inst, pose in zip(plan.objects, instances, resting, strict=True):
        x, y, height = o.position
        body = sim.add_object(inst, pose, o.rgba)
        pose = _lift(sim, body, pose, [table], 0.0)
        if bodies and sim.clearance(body, bodies, reach=2 * spec.drop_spacing) < spec.drop_spacing:
            if stack and _stack(sim, spec, body, pose, x, y, bodies, height):
                stacked += 1
            else:
                _slide_aside(sim, body, pose, bodies, spec.drop_spacing)
        bodies.append(body)
    return bodies, stacked


def _stack(sim: Simulator, spec: SceneSpec, body: int, pose: Pose, x: float, y: float,
           bodies: list[int], height: float) -> bool:
    """Drop the body onto the object under its centre of mass, if there is one, and let it come
    to rest there with the objects under it held still. False (the body back at `pose`) when
    nothing is under it or it does not come to rest on them within STACK_STEPS."""
    sim.place(body, _shifted(pose, dx=10.0))  # out of the way of its own ray
    hit = sim.below(x, y)
    sim.place(body, pose)
    if hit not in bodies:
        return False
    _lift(sim, body, pose, bodies, height)
    with sim.held_still(bodies):
        settled, _ = sim.settle_still([body], STACK_STEPS, spec.settle_linear_velocity,
                                      spec.settle_angular_velocity)
    if not settled:
        sim.place(body, pose)
    return settled


def simulate_scene(sim: Simulator, spec: SceneSpec, objects: list[ObjectDef], image_size: int,
                   rng: np.random.Generator) -> SimulatedScene:
    for attempt in range(1, spec.max_redraws + 1):
        plan, instances = sample_scene(spec, objects, image_size, rng)
        resting = [_resting_pose(inst, o.position[0], o.position[1], o.orientation)
                   for o, inst in zip(plan.objects, instances, strict=True)]
        bodies, stacked = put_down(sim, spec, plan, instances, resting)
        settled, steps, bodies, poses = _come_to_rest(sim, spec, plan, instances, bodies, stacked > 0)
        if stacked and not settled:  # the pile does not hold: slide those objects aside instead
            bodies, _ = put_down(sim, spec, plan, instances, resting, stack=False)
            settled, more, bodies, poses = _come_to_rest(sim, spec, plan, instances, bodies, False)
            steps += more
        half = plan.table_size / 2 - 0.005
        if settled and all(on_table(i, p, half) for i, p in zip(instances, poses, strict=True)):
            return SimulatedScene(plan, instances, bodies, poses, attempt, steps)
    raise GraspmeError(f"scene did not settle on the table in {spec.max_redraws} draws")


# The benchmark's at rest: rebuilt from its recorded poses and stepped 1 s, no object moves more
# than 1 mm or turns more than 1 degree (tests/test_at_rest.py). A rebuilt scene first sinks or
# rocks into its fresh contacts (no warm start: a cylinder on its side about 0.5 degrees), then
# stays. The proof: (steps, fraction of that tolerance). Objects alone on the table: 0.1 s shows
# one that starts to roll. A stacked object can slide off its support at about a degree a
# second, which needs a longer window and a tighter bound to show.
AT_REST_M, AT_REST_RAD = 0.001, math.radians(1.0)
PROOF_ALONE = (24, 0.75)
PROOF_STACKED = (72, 0.3)


def _come_to_rest(sim: Simulator, spec: SceneSpec, plan: ScenePlan, instances: list[ObjectInstance],
                  bodies: list[int], stacked: bool) -> tuple[bool, int, list[int], list[Pose]]:
    """Settle the scene and prove its rest: built from its poses alone it must stay within the
    proof's tolerance for the proof's window. Objects put down on the table: the scene as it
    stands is such a build, so the first window is the proof; if it fails, the scene settles,
    is built again and proved again, until the step cap. With objects dropped onto others (the
    objects under them held still while they landed): it is built afresh from its poses and has
    one stricter proof (a pile can creep for seconds); failing it, the caller slides them aside.
    Returns (settled, steps, bodies, poses); the poses are ones a rebuilt scene keeps."""
    lin, ang = spec.settle_linear_velocity, spec.settle_angular_velocity
    window, tolerance = PROOF_STACKED if stacked else PROOF_ALONE
    fresh, steps = not stacked, 0
    if stacked:  # each dropped object came to rest on held supports: build the scene fresh
        bodies, fresh = _rebuild(sim, plan, instances, [sim.pose(b) for b in bodies]), True
    while steps < spec.max_settle_steps:
        if fresh:
            poses = [sim.pose(b) for b in bodies]
            steps += window
            if sim.stays(bodies, window, tolerance * AT_REST_M, tolerance * AT_REST_RAD):
                for b, p in zip(bodies, poses, strict=True):  # rendered exactly where labelled
                    sim.place(b, p)
                return True, steps, bodies, poses
            if stacked:
                break
        settled, n = sim.settle_still(bodies, spec.max_settle_steps - steps, lin, ang)
        steps += n
        if not settled:
            break
        bodies, fresh = _rebuild(sim, plan, instances, [sim.pose(b) for b in bodies]), True
    return False, steps, bodies, [sim.pose(b) for b in bodies]


def _rebuild(sim: Simulator, plan: ScenePlan, instances: list[ObjectInstance],
             poses: list[Pose]) -> list[int]:
    """The scene built afresh from the objects' poses alone."""
    _bare_table(sim, plan)
    return [sim.add_object(inst, pose, o.rgba)
            for o, inst, pose in zip(plan.objects, instances, poses, strict=True)]


def _bare_table(sim: Simulator, plan: ScenePlan) -> int:
    """The simulator reset to the plan's table alone; the table's body."""
    sim.reset()
    return sim.add_table(plan.table_size, plan.table_size, plan.table_thickness, plan.table_rgba)
