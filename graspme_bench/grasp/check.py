"""`objects check-grasps`: do an object type's true manifolds hold when grasped?

A definition's keypoints say where the fingers' closing centre goes. Here each type's sampled
instances are dropped alone on the table in several resting poses, and grasps are tried with
the benchmark's gripper (grasp/gripper.py) at points sampled along the manifold in 3-D (uniform
by arc length along a line, by area inside a surface's polygon): the closing centre at the point,
the fingers closing horizontally across the manifold, straight down (from the side where the
manifold runs steeper than 45 degrees, as up a standing bottle), backed off if the open gripper
would reach into the table. A type whose manifold a gripper cannot close on is a
defect of the benchmark, whatever a model predicts.

Instance i, pose p and the grasps of type t come from SeedSequence([seed, code(t), i, p]): the
report depends on the seed alone, not on the worker count.
"""

from __future__ import annotations

import numpy as np

from graspme_bench.errors import GraspmeError
from graspme_bench.grasp.evaluate import wilson
from graspme_bench.grasp.geometry import GraspPose, clear_of_table, frame
from graspme_bench.grasp.gripper import DEFAULT
from graspme_bench.grasp.trial import GraspScene, SceneObject
from graspme_bench.objects.catalog import load_catalog
from graspme_bench.objects.instance import sample_instance
from graspme_bench.processes import results_in_order, worker_pool
from graspme_bench.progress import Progress
from graspme_bench.sim.physics import Pose, Simulator
from graspme_bench.sim.scene import random_quaternion
from graspme_bench.specs.registry import _code

TABLE = 1.0  # m, the side of the table the object is dropped on
DROP_HEIGHT = 0.05  # m of clearance between the object's lowest point and the table at the drop
MAX_SETTLE_STEPS = 1440
TARGETS = {"simple": 0.95, "complex": 0.85}  # the success each type must reach (docs/OBJECTS.md)


def _rng(*key: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(list(key))))


def sample_manifold_3d(points: np.ndarray, manifold: str, n: int, rng: np.random.Generator
                       ) -> tuple[np.ndarray, np.ndarray]:
    """n points [n, 3] on the manifold through `points` [k, 3] and the manifold's direction at
    each [n, 3]: along a line uniformly by arc length (its segment's direction); inside a
    surface's polygon (a fan from its first point) uniformly by area (its principal axis)."""
    pts = np.asarray(points, float)
    if manifold == "surface" and len(pts) >= 3:
        a, b, c = pts[0], pts[1:-1], pts[2:]
        areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        tri = rng.choice(len(areas), size=n, p=areas / areas.sum())
        r1, r2 = rng.random(n), rng.random(n)
        s = np.sqrt(r1)
        out = (1 - s)[:, None] * a + (s * (1 - r2))[:, None] * b[tri] + (s * r2)[:, None] * c[tri]
        centred = pts - pts.mean(axis=0)
        axis = np.linalg.eigh(centred.T @ centred)[1][:, -1]
        return out, np.tile(axis, (n, 1))
    seg = np.diff(pts, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    s = rng.uniform(0, cum[-1], n)
    idx = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    t = (s - cum[idx]) / np.maximum(lengths[idx], 1e-12)
    return pts[idx] + t[:, None] * seg[idx], seg[idx] / np.maximum(lengths[idx], 1e-12)[:, None]


def grasp_at(point: np.ndarray, direction: np.ndarray, corners: np.ndarray) -> GraspPose:
    """The grasp at `point` across a manifold of 3-D `direction`: straight down, the fingers
    closing horizontally across the manifold, where the manifold runs within 45 degrees of
    horizontal; from the side (horizontally, along -x) where it runs steeper, as for a standing
    bottle, whose lower part no gripper reaches from above past its top."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    along = np.array([d[0], d[1], 0.0])
    if np.linalg.norm(along) >= np.sqrt(0.5):
        down = np.array([0.0, 0.0, -1.0])
        closing = np.cross(down, along / np.linalg.norm(along))
        return clear_of_table(GraspPose(np.asarray(point, float), frame(down, closing)), corners)
    approach = np.array([-1.0, 0.0, 0.0])
    closing = np.cross(approach, d)  # horizontal, across the manifold
    if np.linalg.norm(closing) < 1e-6:
        closing = np.array([0.0, 1.0, 0.0])
    return clear_of_table(GraspPose(np.asarray(point, float), frame(approach, closing)), corners)


def _type_trials(job: tuple) -> dict:
    """All trials of one type (runs in a worker): {"type", "trials", "held", "poses"}."""
    name, instances, poses, grasps, seed, defs_dir = job
    defn = load_catalog(defs_dir)[name]
    corners = DEFAULT.corners()
    held = trials = 0
    per_pose = []
    sim = Simulator(renderer="none")
    try:
        for i in range(instances):
            for p in range(poses):
                rng = _rng(seed, _code(name), i, p)
                inst = sample_instance(defn, rng)
                q = random_quaternion(rng)
                lowest = Pose((0.0, 0.0, 0.0), q).apply(inst.vertices)[:, 2].min()
                sim.reset()
                sim.add_table(TABLE, TABLE, 0.05, (0.5, 0.5, 0.5, 1.0))
                body = sim.add_object(inst, Pose((0.0, 0.0, DROP_HEIGHT - lowest), q), (0.5, 0.5, 0.5, 1.0))
                sim.settle([body], MAX_SETTLE_STEPS, 0.01, 0.1)
                pose = sim.pose(body)
                world = pose.apply(inst.keypoints)
                pts, dirs = sample_manifold_3d(world, defn.manifold, grasps, rng)
                ok = 0
                with GraspScene(TABLE, [SceneObject(1, inst, pose)], sim=sim) as scene:
                    for x, d in zip(pts, dirs, strict=True):
                        ok += scene.trial(1, grasp_at(x, d, corners)).held
                held += ok
                trials += len(pts)
                per_pose.append({"instance": i, "pose": p, "held": ok, "trials": len(pts)})
    finally:
        sim.close()
    return {"type": name, "trials": trials, "held": held, "poses": per_pose}


def check_grasps(types: list[str] | None = None, instances: int = 10, poses: int = 3, grasps: int = 4,
                 seed: int = 0, workers: int = 1, defs_dir: str | None = None,
                 progress: bool = False) -> dict:
    """The report {"types": {name: {"trials", "held", "success", "ci95", "target", "passes",
    "poses"}}, "settings": {...}} for `types` (default: every type of the catalog in
    `defs_dir`, the shipped object_defs/ by default)."""
    cat = load_catalog(defs_dir)
    names = sorted(types or cat)
    unknown = [n for n in names if n not in cat]
    if unknown:
        raise GraspmeError(f"unknown object type {unknown[0]!r}; known: {', '.join(cat)}")
    defs_dir = None if defs_dir is None else str(defs_dir)
    jobs = [(n, instances, poses, grasps, seed, defs_dir) for n in names]
    bar = Progress(len(jobs), "check-grasps", unit="types", enabled=progress)
    results = []
    if workers <= 1 or len(jobs) == 1:
        for j in jobs:
            results.append(_type_trials(j))
            bar.update(1)
    else:
        with worker_pool(min(workers, len(jobs))) as pool:
            for r in results_in_order(pool, _type_trials, jobs):
                results.append(r)
                bar.update(1)
    out = {}
    for r in results:
        lo, hi = wilson(r["held"], r["trials"])
        target = TARGETS[cat[r["type"]].set]
        success = r["held"] / r["trials"] if r["trials"] else 0.0
        out[r["type"]] = {"trials": r["trials"], "held": r["held"], "success": round(success, 4),
                          "ci95": [round(lo, 4), round(hi, 4)], "target": target,
                          "passes": success >= target, "poses": r["poses"]}
    return {"types": out, "settings": {"instances": instances, "poses": poses, "grasps": grasps,
                                       "seed": seed, "approach": "top", "gripper": DEFAULT.to_dict()}}
