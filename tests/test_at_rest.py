"""At rest means at rest: generated scenes, rebuilt from their index at the recorded poses and
stepped 1 s more, keep every object within 1 mm and 1 degree; every object rests on the table or
on another object (no gap), none sinks into another. And the geometry that puts objects down: a
hull put down on its resting face has its centre of mass over its support, whatever the
orientation it was held in."""

import numpy as np
import pybullet as pb
import pytest
from scipy.spatial import ConvexHull, Delaunay
from scipy.spatial.transform import Rotation

from graspme_bench.grasp.trial import TABLE_THICKNESS, scene_objects
from graspme_bench.sim.physics import TIME_STEP, Simulator
from graspme_bench.sim.resting import quaternion, resting_rotation
from graspme_bench.sim.simulate import AT_REST_M, AT_REST_RAD

SCENES = 12


@pytest.fixture(scope="module", params=["simple", "complex", "part", "unseen"])
def split_ds(request, tmp_path_factory):
    from tests.conftest import _generate

    name = request.param
    return _generate(tmp_path_factory, f"rest-{name}", name, "test", SCENES, size=64) / "test"


def _turned(q0, q1) -> float:
    return 2.0 * float(np.arccos(min(1.0, abs(float(np.dot(q0, q1))))))


def test_rebuilt_scenes_stay_put_rest_on_something_and_do_not_overlap(split_ds):
    tables, objects = scene_objects(split_ds, set(range(SCENES)))
    assert len(objects) == SCENES
    with Simulator(renderer="none") as sim:
        for i, objs in sorted(objects.items()):
            sim.reset()
            table = sim.add_table(tables[i], tables[i], TABLE_THICKNESS, (0.5, 0.5, 0.5, 1.0))
            bodies = [sim.add_object(o.instance, o.pose, (0.5, 0.5, 0.5, 1.0)) for o in objs]
            for o, b in zip(objs, bodies, strict=True):
                others = [c for c in bodies if c != b]
                # pybullet's own distance between the collision shapes (margins included)
                gap = min(p[8] for c in [table, *others]
                          for p in pb.getClosestPoints(b, c, 0.05, physicsClientId=sim.client))
                assert gap < 0.001, (split_ds, i, o.type, "floats", gap)
                c_id = sim.client
                touching = [p[8] for c in others
                            for p in pb.getClosestPoints(b, c, 0.0, physicsClientId=c_id)]
                deepest = min(touching, default=0.0)
                assert deepest > -0.002, (split_ds, i, o.type, "sinks into another", deepest)
            sim.step(round(1.0 / TIME_STEP))
            for o, b in zip(objs, bodies, strict=True):
                now = sim.pose(b)
                moved = float(np.linalg.norm(np.subtract(now.position, o.pose.position)))
                turned = _turned(o.pose.orientation, now.orientation)
                assert moved <= AT_REST_M and turned <= AT_REST_RAD, (
                    split_ds, i, o.type, f"{1000 * moved:.2f} mm", f"{np.degrees(turned):.2f} deg")


def _support_holds_com(points: np.ndarray, com: np.ndarray, rot: np.ndarray) -> bool:
    """Whether, with the object turned by `rot`, its lowest points form a face (three or more,
    not on a line) and the centre of mass lies over that face: the definition of resting."""
    world = points @ rot.T
    low = world[world[:, 2] < world[:, 2].min() + 1e-9][:, :2]
    if len(low) < 3 or np.linalg.matrix_rank(low - low[0], tol=1e-9) < 2:
        return False
    return bool(Delaunay(low).find_simplex((rot @ com)[:2], tol=1e-9) >= 0)


def test_a_hull_put_down_rests_with_its_centre_of_mass_over_its_support():
    rng = np.random.default_rng(0)
    for trial in range(60):
        points = rng.normal(size=(40, 3)) * rng.uniform(0.02, 0.1, size=3)
        hull = ConvexHull(points)
        # a centre of mass anywhere inside the hull, often far from its centroid
        w = rng.dirichlet(np.full(len(hull.vertices), 0.3))
        com = w @ points[hull.vertices]
        held = Rotation.random(random_state=trial).as_matrix()
        rot = resting_rotation(points, com, held)
        assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-12)
        assert _support_holds_com(points, com, rot), trial


def test_putting_down_tips_the_shortest_way_and_keeps_the_heading():
    # A box 10 x 6 x 2 cm: held with its large face almost down, it lands on that face, turned
    # only about a horizontal axis (the heading it was held in is kept).
    points = np.array([[x, y, z] for x in (-0.05, 0.05) for y in (-0.03, 0.03) for z in (-0.01, 0.01)])
    held = Rotation.from_euler("xyz", [8, -5, 40], degrees=True).as_matrix()
    rot = resting_rotation(points, np.zeros(3), held)
    assert np.ptp((points @ rot.T)[:, 2]) == pytest.approx(0.02)
    turn = Rotation.from_matrix(rot @ held.T).as_rotvec()
    assert abs(turn[2]) < 1e-9 and np.degrees(np.linalg.norm(turn)) < 10
    # A leaning tower (a parallelepiped whose top is shifted 3 widths sideways): stood upright
    # on its base, its centre of mass is not over the base, so it tips over onto a side.
    base = np.array([[x, y, 0.0] for x in (0.0, 0.02) for y in (0.0, 0.02)])
    tower = np.concatenate([base, base + [0.06, 0.0, 0.1]])
    com = tower.mean(axis=0)
    rot = resting_rotation(tower, com, np.eye(3))
    assert not np.allclose(rot, np.eye(3))
    assert not _support_holds_com(tower, com, np.eye(3)) and _support_holds_com(tower, com, rot)


def test_quaternion_matches_scipy():
    for i in range(200):
        r = Rotation.random(random_state=i)
        q = np.array(quaternion(r.as_matrix()))
        ref = r.as_quat()
        assert np.allclose(q, ref if ref[3] >= 0 else -ref, atol=1e-12)
