"""Keypoint visibility on constructed scenes, rendered as generation renders them and labelled by
the generation's own annotator, against what the geometry says (docs/FORMAT.md, "Visibility"):
a keypoint inside its object is seen through the part it lies in, however far the ray runs in
it; another object in front hides it; so does another part of its own object with air between
(a mug's handle, the mug's near wall for a keypoint in its far wall)."""

import math

import numpy as np
import pytest

from graspme_bench.annotate import annotate_object, instance_map
from graspme_bench.objects.catalog import default_catalog
from graspme_bench.objects.instance import build_instance
from graspme_bench.sim.camera import hemisphere_camera
from graspme_bench.sim.physics import Pose, Simulator
from graspme_bench.sim.render import render

SIZE = 160
CAT = default_catalog()
APPLE = {"r": 0.034, "squash": 0.9, "dimple": 0.14, "stem_r": 0.003, "stem_h": 0.016}
MUG = {"R": 0.027, "H": 0.07, "wall": 0.005, "bottom": 0.008, "hf": 0.33, "tube": 0.0055}
BLOCK = {"length": 0.08, "width": 0.07, "height": 0.07}


def _quat(axis, deg):
    a = math.radians(deg) / 2
    return tuple(float(v) for v in (*(np.asarray(axis, float) * math.sin(a)), math.cos(a)))


@pytest.fixture(scope="module")
def sim():
    with Simulator() as s:
        yield s


def _flags(sim, objects, camera, which=0):
    """Render `objects` [(type, params, pose)] on a table and label object `which`: its flags."""
    sim.reset()
    sim.add_table(1.0, 1.0, 0.05, (0.5, 0.5, 0.5, 1.0))
    insts, bodies = [], []
    for type_name, params, pose in objects:
        inst = build_instance(CAT[type_name], params)
        insts.append((inst, pose))
        bodies.append(sim.add_object(inst, pose, (0.8, 0.3, 0.2, 1.0)))
    frame = render(sim, camera)
    inst_map = np.asfortranarray(instance_map(frame.segmentation, bodies))
    inst, pose = insts[which]
    a = annotate_object(defn=CAT[objects[which][0]], category_id=1, instance_id=which + 1, ann_id=1,
                        image_id=0, vertices=inst.vertices, faces=inst.faces, keypoints=inst.keypoints,
                        pose=pose, K=camera.intrinsics("tiny"), world_to_camera=camera.world_to_camera(),
                        instances=inst_map, depth=frame.depth, num_keypoints=len(inst.keypoints),
                        keypoint_depths=inst.keypoint_depths)
    return a["keypoints"][2::3]


def _camera(azimuth, elevation, target, distance=0.45):
    return hemisphere_camera(azimuth, elevation, distance, target, 45.0, SIZE, 0.05, 3.0)


def _lying_apple():
    # its axis along y (turned 90 degrees about x), resting on its side
    return ("apple", APPLE, Pose((0.0, 0.0, 0.034), _quat((1, 0, 0), 90)))


@pytest.mark.parametrize("azimuth, elevation", [(0, 80), (30, 60), (120, 45), (250, 70)])
def test_a_lying_apple_alone_shows_every_keypoint(sim, azimuth, elevation):
    """Its keypoints lie on its axis, 10-30 mm under its skin as seen from above: the 1.2 rule
    (the surface no further in front than the nearest surface) hid most of them."""
    assert _flags(sim, [_lying_apple()], _camera(azimuth, elevation, (0, 0, 0.03))) == [2, 2, 2]


def test_an_apple_behind_another_object_is_hidden(sim):
    block = ("cuboid", BLOCK, Pose((0.09, 0.0, 0.035), (0.0, 0.0, 0.0, 1.0)))  # between it and the camera
    assert _flags(sim, [_lying_apple(), block], _camera(0, 12, (0, 0, 0.03))) == [1, 1, 1]
    assert _flags(sim, [_lying_apple(), block], _camera(180, 12, (0, 0, 0.03))) == [2, 2, 2]


def test_a_mug_hides_a_keypoint_behind_its_handle_and_behind_its_near_wall(sim):
    """Upright, its handle towards +x; keypoints in its wall at -x (kp1) and +x (kp2), mid-height.
    Seen low from +x, kp2 is behind the handle (air between), kp1 behind the near wall and the
    cavity; from -x, kp1 is in plain view in the wall, kp2 behind the cavity."""
    mug = ("mug", MUG, Pose((0.0, 0.0, 0.035), (0.0, 0.0, 0.0, 1.0)))
    assert _flags(sim, [mug], _camera(0, 3, (0, 0, 0.035))) == [1, 1]
    assert _flags(sim, [mug], _camera(180, 3, (0, 0, 0.035))) == [2, 1]
