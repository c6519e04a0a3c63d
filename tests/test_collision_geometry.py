"""The collision shape pybullet builds from an object's collision file is the convex hulls of
its pieces: every hull vertex of every piece is there, and nothing else (a face list that
missed a vertex, or a piece read into the wrong group, would change the hull)."""

import numpy as np
import pybullet as pb
import pytest
from scipy.spatial import ConvexHull

from graspme_bench.objects.catalog import default_catalog
from graspme_bench.objects.instance import build_instance, sample_params
from graspme_bench.sim.physics import Simulator

# pybullet's hull builder rounds the points to a grid (integer arithmetic) scaled to the
# shape's size: up to about 1e-4 of its extent seen
GRID = 3e-4


@pytest.mark.parametrize("name", sorted(default_catalog()))
def test_collision_hull_is_the_pieces_hulls(name):
    defn = default_catalog()[name]
    rng = np.random.default_rng(11)
    with Simulator(renderer="none") as sim:
        for _ in range(2):
            inst = build_instance(defn, sample_params(defn, rng))
            col = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(sim._collision_file(inst)),
                                          physicsClientId=sim.client)
            body = pb.createMultiBody(0, col, -1, [0, 0, 0], [0, 0, 0, 1], physicsClientId=sim.client)
            count, got = pb.getMeshData(body, -1, physicsClientId=sim.client)
            got = np.array(got)
            want = np.concatenate([p[ConvexHull(p).vertices] for p in inst.pieces])
            assert count == len(want)
            tol = GRID * float(np.ptp(want, axis=0).max())
            gap = np.abs(want[:, None, :] - got[None]).max(axis=2)
            assert gap.min(axis=1).max() < tol  # every hull vertex is in pybullet's shape
            assert gap.min(axis=0).max() < tol  # and every point of it is a hull vertex
