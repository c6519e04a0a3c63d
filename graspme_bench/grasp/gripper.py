"""A free-floating parallel two-finger gripper built from boxes, with prismatic fingers.

Gripper frame: z is the approach direction (palm to fingertips), x the closing direction (the
fingers move towards each other along x), y the jaw axis (the fingers' width). The frame's
origin is the closing point: midway between the finger pads, `TIP_BEYOND` short of the
fingertips. Sizes are those of a common industrial gripper (an 85 mm stroke, like Robotiq's
2F-85), so that an object wider than the opening cannot be taken across that width.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from graspme_bench.sim.bullet import pb


@dataclass(frozen=True)
class GripperSpec:
    opening: float = 0.085  # m between the finger pads, fully open
    finger_length: float = 0.05  # along z
    finger_thickness: float = 0.01  # along x
    finger_width: float = 0.02  # along y
    tip_beyond: float = 0.01  # fingertips reach this far past the closing point
    palm_size: tuple[float, float, float] = (0.125, 0.04, 0.02)
    force: float = 40.0  # N per finger, the bound of the closing motor
    finger_speed: float = 0.15  # m/s
    friction: float = 1.0  # pads (pybullet multiplies it with the object's 0.7)
    palm_mass: float = 0.4
    finger_mass: float = 0.05

    def to_dict(self) -> dict:
        return asdict(self)

    def corners(self) -> np.ndarray:
        """The corners [24, 3] of the open fingers and the palm, in the gripper frame."""
        t, w, L = self.finger_thickness, self.finger_width, self.finger_length
        out = []
        for sign in (-1, 1):
            x0 = sign * (self.opening / 2 + t / 2)
            out += [(x0 + dx * t / 2, dy * w / 2, self.tip_beyond - L / 2 + dz * L / 2)
                    for dx in (-1, 1) for dy in (-1, 1) for dz in (-1, 1)]
        px, py, pz = self.palm_size
        zc = -(L - self.tip_beyond) - pz / 2
        signs = [(dx, dy, dz) for dx in (-1, 1) for dy in (-1, 1) for dz in (-1, 1)]
        out += [(dx * px / 2, dy * py / 2, zc + dz * pz / 2) for dx, dy, dz in signs]
        return np.array(out)


DEFAULT = GripperSpec()


class Gripper:
    """The gripper as a pybullet body in `client`: base = palm, links 0 and 1 = fingers."""

    def __init__(self, client: int, spec: GripperSpec = DEFAULT):
        self.client, self.spec = client, spec
        s = spec
        c = client
        palm_z = -(s.finger_length - s.tip_beyond) - s.palm_size[2] / 2
        palm = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[v / 2 for v in s.palm_size],
                                       collisionFramePosition=[0, 0, palm_z], physicsClientId=c)
        finger = pb.createCollisionShape(
            pb.GEOM_BOX, halfExtents=[s.finger_thickness / 2, s.finger_width / 2, s.finger_length / 2],
            physicsClientId=c)
        # A finger's frame at its box centre; joint 0 moves along +x (from the -x side), joint 1
        # along -x. At joint position 0 the pads are `opening` apart.
        x0 = s.opening / 2 + s.finger_thickness / 2
        zc = s.tip_beyond - s.finger_length / 2
        self.body = pb.createMultiBody(
            baseMass=s.palm_mass, baseCollisionShapeIndex=palm, basePosition=[0, 0, 5],
            linkMasses=[s.finger_mass] * 2, linkCollisionShapeIndices=[finger, finger],
            linkVisualShapeIndices=[-1, -1], linkPositions=[[-x0, 0, zc], [x0, 0, zc]],
            linkOrientations=[[0, 0, 0, 1]] * 2, linkInertialFramePositions=[[0, 0, 0]] * 2,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2, linkParentIndices=[0, 0],
            linkJointTypes=[pb.JOINT_PRISMATIC] * 2, linkJointAxis=[[1, 0, 0], [-1, 0, 0]],
            physicsClientId=c)
        for link in (0, 1):
            pb.changeDynamics(self.body, link, lateralFriction=s.friction, spinningFriction=0.002,
                              jointLowerLimit=0.0, jointUpperLimit=s.opening / 2, physicsClientId=c)
        # Moved by a fixed constraint to the world (it also carries the gripper's weight).
        self.constraint = pb.createConstraint(self.body, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0],
                                              [0, 0, 0], [0, 0, 5], physicsClientId=c)

    def place(self, position: np.ndarray, orientation: np.ndarray) -> None:
        """Teleport, fingers fully open and at rest, the constraint holding it there."""
        c = self.client
        pb.resetBasePositionAndOrientation(self.body, list(position), list(orientation), physicsClientId=c)
        pb.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0], physicsClientId=c)
        for j in (0, 1):
            pb.resetJointState(self.body, j, 0.0, 0.0, physicsClientId=c)
            pb.setJointMotorControl2(self.body, j, pb.POSITION_CONTROL, targetPosition=0.0,
                                     force=self.spec.force, physicsClientId=c)
        self.hold(position, orientation)

    def hold(self, position, orientation, max_force: float = 500.0) -> None:
        pb.changeConstraint(self.constraint, jointChildPivot=list(position),
                            jointChildFrameOrientation=list(orientation), maxForce=max_force,
                            physicsClientId=self.client)

    def close(self) -> None:
        """Drive both fingers towards full closure with the bounded force."""
        for j in (0, 1):
            pb.setJointMotorControl2(self.body, j, pb.POSITION_CONTROL, targetPosition=self.spec.opening / 2,
                                     force=self.spec.force, maxVelocity=self.spec.finger_speed,
                                     physicsClientId=self.client)

    def touches(self, body: int) -> set[int]:
        """The gripper's links (-1 palm, 0 and 1 fingers) in contact with `body`."""
        return {p[3] for p in pb.getContactPoints(self.body, body, physicsClientId=self.client)}

    def penetrates(self, body: int, tolerance: float = 0.0005) -> bool:
        """Does the gripper overlap `body` by more than `tolerance` (m), now (no stepping)?"""
        pts = pb.getClosestPoints(self.body, body, distance=0.0, physicsClientId=self.client)
        return any(p[8] < -tolerance for p in pts)
