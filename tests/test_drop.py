"""Every object type, dropped onto a plane in pybullet from a random orientation, comes to rest
within 2 simulated seconds, on the plane, not spinning."""

import numpy as np
import pybullet as pb
import pytest

from graspme_bench.objects.instance import sample_instance
from graspme_bench.sim.physics import TIME_STEP, Pose, Simulator

NAMES = ["apple", "banana", "bottle", "camera", "can", "capsule", "cuboid", "cylinder", "grenade",
         "guitar", "gun", "maglite", "mug", "pliers"]


@pytest.fixture(scope="module")
def sim():
    with Simulator() as s:
        yield s


@pytest.mark.parametrize("name", NAMES)
def test_dropped_instance_comes_to_rest(catalog, sim, name):
    for seed in range(6):
        rng = np.random.default_rng(seed)
        inst = sample_instance(catalog[name], rng)
        sim.reset()
        sim.add_table(1.0, 1.0, 0.05, (0.5, 0.5, 0.5, 1))
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        body = sim.add_object(inst, Pose((0, 0, 0.2), tuple(q)), (1, 0, 0, 1))
        settled, steps = sim.settle([body], max_steps=int(2.0 / TIME_STEP), lin_thr=0.01, ang_thr=0.1)
        assert settled, (name, seed)
        world = sim.pose(body).apply(inst.vertices)
        assert world[:, 2].min() > -0.003, (name, seed, world[:, 2].min())  # not sunk in
        assert world[:, 2].min() < 0.003, (name, seed)  # touching the table, not hovering
        lin, ang = pb.getBaseVelocity(body, physicsClientId=sim.client)
        assert np.linalg.norm(ang) < 0.1 and np.linalg.norm(lin) < 0.01
        assert abs(world[:, :2].mean(axis=0)).max() < 0.5  # still on the table
