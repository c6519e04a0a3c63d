"""A pybullet client in DIRECT mode holding one scene at a time.

Every call is bound to this client's id; nothing touches pybullet's global connection, so
several simulators can live in one process. `reset` returns the client to the same state
whatever it simulated before, which is what makes scenes independent of their order.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from graspme_bench import exact
from graspme_bench.errors import GraspmeError
from graspme_bench.objects.instance import ObjectInstance
from graspme_bench.sim.bullet import pb, quiet

TIME_STEP = 1.0 / 240.0
GRAVITY = -9.81
SOLVER_ITERATIONS = 50
OBJECT_FRICTION = 0.7
TABLE_FRICTION = 0.8
# A little rolling and spinning friction so cylinders and apples come to rest on a table.
ROLLING_FRICTION = 0.002
SPINNING_FRICTION = 0.002
# At rest: every body stays this close to where it was when the calm began, for this long
# (speeds averaged over the window, so the solver's jitter does not hide a slow creep or tilt).
REST_STEPS = 24  # 0.1 s
CHECK_EVERY = 6
# Air and contact losses pybullet does not model; damps the rocking of light, curved objects.
LINEAR_DAMPING = 0.05
ANGULAR_DAMPING = 0.3


def _moved(a: tuple, b: tuple) -> tuple[float, float]:
    """How far a body went between two (position, quaternion) states: metres and radians."""
    d = float(exact.norm(np.subtract(b[0], a[0])))
    dot = min(1.0, abs(float(exact.dot(a[1], b[1]))))
    return d, 2.0 * math.acos(dot)


@lru_cache(maxsize=1024)
def _fan(n: int) -> str:
    """OBJ faces fanning over the n vertices just written (indices counted back from the last,
    so the text depends on n alone). pybullet builds a convex hull from the vertices its faces
    use, in the order they use them: the fan from the first vertex uses them all."""
    j = np.arange(1, n - 1) - n
    return _rows("f %d %d %d\n", np.column_stack([np.full(n - 2, -n), j, j + 1]))


def _rows(fmt: str, a: np.ndarray) -> str:
    """One line of `fmt` per row of `a`, in one formatting call (a mesh has hundreds of rows)."""
    return (fmt * len(a)) % tuple(np.asarray(a).ravel().tolist())


@dataclass(frozen=True)
class Pose:
    """The object frame in the world: position (m) and quaternion (x, y, z, w)."""

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]

    def matrix(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = np.array(pb.getMatrixFromQuaternion(self.orientation)).reshape(3, 3)
        m[:3, 3] = self.position
        return m

    def apply(self, points: np.ndarray) -> np.ndarray:
        m = self.matrix()
        return exact.transform(points, m[:3, :3], m[:3, 3])


class Simulator:
    """One pybullet client. Use as a context manager, or call close()."""

    def __init__(self, mesh_dir: str | Path | None = None, renderer: str = "tiny"):
        """renderer: "tiny" or "egl" (how visual shapes are made), or "none" for physics only
        (no visual shapes: grasp trials)."""
        self.client = pb.connect(pb.DIRECT)
        self.renderer = renderer
        if renderer == "egl":
            self._load_egl()
        # Collision meshes pass through files pybullet reads once and that are removed at once;
        # only EGL's visual meshes stay on disk, in a folder made when the first is written.
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._mesh_dir = Path(mesh_dir) if mesh_dir else None
        self._com: dict[int, np.ndarray] = {}
        self._mass: dict[int, float] = {}
        # Seconds spent inside pybullet's physics (reset, bodies, stepping until rest): the
        # benchmark compares the whole pipeline against this plus the rendering time.
        self.bullet_seconds = 0.0
        self.reset()

    @contextmanager
    def _timed(self):
        t = time.perf_counter()
        try:
            yield
        finally:
            self.bullet_seconds += time.perf_counter() - t

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.client is not None and pb.isConnected(self.client):
            with quiet():  # the EGL plugin says "Destroy EGL OpenGL window." on the way out
                pb.disconnect(self.client)
        self.client = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def _load_egl(self) -> None:
        """pybullet's EGL plugin (hardware OpenGL, or Mesa's llvmpipe on a CPU machine)."""
        import pkgutil

        loader = pkgutil.get_loader("eglRenderer")
        plugin = -1
        if loader is not None:
            with quiet():
                plugin = pb.loadPlugin(loader.get_filename(), "_eglRendererPlugin",
                                       physicsClientId=self.client)
        if plugin < 0:
            pb.disconnect(self.client)
            self.client = None
            raise GraspmeError("the EGL renderer is not available here (pybullet's eglRenderer plugin "
                               "did not load: no EGL/OpenGL driver); use --renderer tiny")
        with quiet():  # it prints the GL vendor with each of its first two images (measured): made here
            for _ in range(2):
                pb.getCameraImage(1, 1, renderer=pb.ER_BULLET_HARDWARE_OPENGL, physicsClientId=self.client)

    def reset(self) -> None:
        c = self.client
        with self._timed():
            pb.resetSimulation(physicsClientId=c)
            pb.setPhysicsEngineParameter(fixedTimeStep=TIME_STEP, numSolverIterations=SOLVER_ITERATIONS,
                                         deterministicOverlappingPairs=1, physicsClientId=c)
            pb.setGravity(0, 0, GRAVITY, physicsClientId=c)
        self._com, self._mass = {}, {}

    # -- bodies -----------------------------------------------------------------------------

    def add_table(self, size_x: float, size_y: float, thickness: float,
                  rgba: tuple[float, float, float, float]) -> int:
        """A static box whose top face is the plane z = 0."""
        with self._timed():
            return self._add_table(size_x, size_y, thickness, rgba)

    def _add_table(self, size_x, size_y, thickness, rgba) -> int:
        c = self.client
        half = [size_x / 2, size_y / 2, thickness / 2]
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=list(rgba),
                                   specularColor=[0.1, 0.1, 0.1], physicsClientId=c)
        body = pb.createMultiBody(0, col, vis, [0, 0, -thickness / 2], physicsClientId=c)
        pb.changeDynamics(body, -1, lateralFriction=TABLE_FRICTION, physicsClientId=c)
        self._com[body] = np.zeros(3)
        return body

    def add_object(self, inst: ObjectInstance, pose: Pose, rgba: tuple[float, float, float, float]) -> int:
        """Add an instance with its object frame at `pose`. Collision is a compound of its
        convex pieces, loaded from an OBJ file with one object per piece."""
        col_file = self._collision_file(inst)
        with self._timed():
            return self._add_object(inst, pose, rgba, col_file)

    def _add_object(self, inst, pose, rgba, col_file) -> int:
        c = self.client
        col = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(col_file), physicsClientId=c)
        col_file.unlink(missing_ok=True)  # read once; the folder must not grow over long runs
        if self.renderer == "none":
            vis = -1
        elif self.renderer == "egl":  # the EGL plugin draws only meshes loaded from files
            vis_file = self._visual_file(inst)
            vis = pb.createVisualShape(pb.GEOM_MESH, fileName=str(vis_file), rgbaColor=list(rgba),
                                       specularColor=[0.4, 0.4, 0.4], physicsClientId=c)
        else:
            vis = pb.createVisualShape(
                pb.GEOM_MESH, vertices=inst.vertices.tolist(), indices=inst.faces.reshape(-1).tolist(),
                rgbaColor=list(rgba), specularColor=[0.4, 0.4, 0.4], physicsClientId=c)
        com = np.asarray(inst.inertial_origin, float)
        # createMultiBody takes the link frame (our object frame) and the centre of mass
        # relative to it; getBasePositionAndOrientation then reports the centre of mass.
        body = pb.createMultiBody(
            baseMass=inst.mass, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
            basePosition=list(pose.position), baseOrientation=list(pose.orientation),
            baseInertialFramePosition=com.tolist(), physicsClientId=c)
        pb.changeDynamics(body, -1, lateralFriction=OBJECT_FRICTION,
                          rollingFriction=ROLLING_FRICTION, spinningFriction=SPINNING_FRICTION,
                          linearDamping=LINEAR_DAMPING, angularDamping=ANGULAR_DAMPING,
                          physicsClientId=c)
        self._com[body], self._mass[body] = com, inst.mass
        return body

    @property
    def mesh_dir(self) -> Path:
        if self._mesh_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="graspme-meshes-")
            self._mesh_dir = Path(self._tmp.name)
        return self._mesh_dir

    def _collision_file(self, inst: ObjectInstance) -> Path:
        # Named by the mesh's digest: pybullet caches files it has read by name, so a name must
        # never come back with other contents. Without a mesh folder, in the temporary folder
        # with this process's id (no folder to leave behind; no other process removes it first).
        if self._mesh_dir is None:
            path = Path(tempfile.gettempdir()) / f"graspme-{inst.digest()[:24]}-{os.getpid()}.obj"
        else:
            path = self._mesh_dir / f"{inst.digest()[:24]}.obj"
        if not path.exists():
            parts = [f"o piece{i}\n" + _rows("v %.9f %.9f %.9f\n", piece) + _fan(len(piece))
                     for i, piece in enumerate(inst.pieces)]
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text("".join(parts))
            os.replace(tmp, path)
        return path

    def _visual_file(self, inst: ObjectInstance) -> Path:
        path = self.mesh_dir / f"{inst.digest()[:24]}-visual.obj"
        if not path.exists():
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(_rows("v %.9f %.9f %.9f\n", inst.vertices) + _rows("f %d %d %d\n", inst.faces + 1))
            os.replace(tmp, path)
        return path

    # -- state ------------------------------------------------------------------------------

    def pose(self, body: int) -> Pose:
        """The object frame's pose (not pybullet's centre-of-mass frame)."""
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
        rot = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
        origin = np.asarray(pos) - exact.matmul(rot, self._com[body])
        return Pose(tuple(origin.tolist()), tuple(orn))

    def place(self, body: int, pose: Pose) -> None:
        """Put a body's object frame at `pose`, at rest."""
        rot = np.array(pb.getMatrixFromQuaternion(pose.orientation)).reshape(3, 3)
        com = np.asarray(pose.position) + exact.matmul(rot, self._com[body])
        with self._timed():
            pb.resetBasePositionAndOrientation(body, com.tolist(), list(pose.orientation),
                                               physicsClientId=self.client)
            pb.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def clearance(self, body: int, others: list[int], reach: float = 0.05) -> float:
        """The gap (m) between `body` and the nearest of `others` as the contact solver sees it
        (collision margins included); negative when they overlap; `reach` when none is nearer."""
        with self._timed():
            gap = reach
            for other in others:
                for p in pb.getClosestPoints(body, other, distance=reach, physicsClientId=self.client):
                    gap = min(gap, p[8])
            return gap

    def below(self, x: float, y: float, top: float = 2.0) -> int:
        """The body the vertical line through (x, y) meets first coming down from `top`
        (-1 for none)."""
        with self._timed():
            return int(pb.rayTest([x, y, top], [x, y, -1.0], physicsClientId=self.client)[0][0])

    @contextmanager
    def held_still(self, bodies: list[int]):
        """Within the block the bodies are static (mass 0); after it they have their masses back."""
        c = self.client
        with self._timed():
            inertia = [pb.getDynamicsInfo(b, -1, physicsClientId=c)[2] for b in bodies]
            for b in bodies:
                pb.changeDynamics(b, -1, mass=0.0, physicsClientId=c)
        try:
            yield
        finally:
            with self._timed():
                for b, i in zip(bodies, inertia, strict=True):
                    pb.changeDynamics(b, -1, mass=self._mass[b], localInertiaDiagonal=i, physicsClientId=c)

    def velocity(self, body: int) -> tuple[float, float]:
        lin, ang = pb.getBaseVelocity(body, physicsClientId=self.client)
        return float(exact.norm(lin)), float(exact.norm(ang))

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            pb.stepSimulation(physicsClientId=self.client)

    def settle(self, bodies: list[int], max_steps: int, lin_thr: float, ang_thr: float,
               calm_steps: int = 24, check_every: int = 8) -> tuple[bool, int]:
        """Step until every body has moved slower than the thresholds (m/s, rad/s) for
        `calm_steps` steps in a row, or `max_steps` pass. Returns (settled, steps taken)."""
        with self._timed():
            return self._settle(bodies, max_steps, lin_thr, ang_thr, calm_steps, check_every)

    def _settle(self, bodies, max_steps, lin_thr, ang_thr, calm_steps, check_every):
        calm = 0
        for step in range(check_every, max_steps + 1, check_every):
            self.step(check_every)
            moving = any(v > lin_thr or w > ang_thr for v, w in map(self.velocity, bodies))
            calm = 0 if moving else calm + check_every
            if calm >= calm_steps:
                return True, step
        return False, max_steps

    def settle_still(self, bodies: list[int], max_steps: int, lin_thr: float, ang_thr: float,
                     rest_steps: int = REST_STEPS, check_every: int = CHECK_EVERY) -> tuple[bool, int]:
        """Step until every body has stayed, for `rest_steps` steps, within lin_thr * t metres and
        ang_thr * t radians of its pose when that calm began (t = rest_steps * TIME_STEP: the
        thresholds are average speeds, m/s and rad/s), or `max_steps` pass.
        Returns (settled, steps taken)."""
        with self._timed():
            return self._still(bodies, max_steps, lin_thr, ang_thr, rest_steps, check_every)

    def stays(self, bodies: list[int], steps: int, max_m: float, max_rad: float,
              check_every: int = CHECK_EVERY) -> bool:
        """Step `steps` steps; whether every body stayed within `max_m` metres and `max_rad`
        radians of where it started all along."""
        with self._timed():
            start = self._states(bodies)
            for _ in range(check_every, steps + 1, check_every):
                self.step(check_every)
                if any(d > max_m or r > max_rad for d, r in map(_moved, start, self._states(bodies))):
                    return False
            return True

    def _states(self, bodies: list[int]) -> list[tuple]:
        """pybullet's (centre-of-mass position, orientation) of each body."""
        return [pb.getBasePositionAndOrientation(b, physicsClientId=self.client) for b in bodies]

    def _still(self, bodies, max_steps, lin_thr, ang_thr, rest_steps, check_every):
        window = rest_steps * TIME_STEP
        max_d, max_a = lin_thr * window, ang_thr * window
        anchor, since = self._states(bodies), 0
        for step in range(check_every, max_steps + 1, check_every):
            self.step(check_every)
            now = self._states(bodies)
            moved = [_moved(a, b) for a, b in zip(anchor, now, strict=True)]
            if any(d > max_d or r > max_a for d, r in moved):
                anchor, since = now, step
            elif step - since >= rest_steps:
                return True, step
        return False, max_steps

    def aabb(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = pb.getAABB(body, physicsClientId=self.client)
        return np.array(lo), np.array(hi)
