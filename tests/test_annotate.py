"""annotate_object on constructed renders: a camera at the origin looking along +z, hand-painted
segmentation and depth, so that every visibility case (and the symmetric swap's condition) is
set up on purpose rather than hoped for in generated scenes."""

import numpy as np
import pytest

from graspme_bench.annotate import annotate_object
from graspme_bench.objects.catalog import default_catalog
from graspme_bench.sim.physics import Pose

SIZE = 64
K = np.array([[100.0, 0, 32], [0, 100.0, 32], [0, 0, 1]])
T = np.eye(4)  # world = OpenCV camera frame
KP = np.array([[-0.1, 0.0, 0.0], [0.1, 0.0, 0.0]])  # object frame; they project to (22, 32), (42, 32)
IDENTITY = Pose((0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0))  # the object 1 m in front of the camera


def _render(visible: tuple[bool, bool]):
    """Instance 1 (the object) fills a band through both keypoints at depth 1.0; where a
    keypoint is to be hidden, instance 2 sits in front of it (depth 0.5) over a 5 x 5 patch."""
    inst = np.zeros((SIZE, SIZE), np.uint8)
    depth = np.full((SIZE, SIZE), 2.0)
    inst[28:37, 18:47], depth[28:37, 18:47] = 1, 1.0
    for (u, v), shown in zip(((22, 32), (42, 32)), visible, strict=True):
        if not shown:
            inst[v - 2:v + 3, u - 2:u + 3], depth[v - 2:v + 3, u - 2:u + 3] = 2, 0.5
    return inst, depth


def _annotate(type_name: str, visible, num_keypoints=2):
    inst, depth = _render(visible)
    a = annotate_object(defn=default_catalog()[type_name], category_id=1, instance_id=1, ann_id=1,
                        image_id=0, vertices=KP, keypoints=KP, pose=IDENTITY, K=K,
                        world_to_camera=T, instances=inst, depth=depth, num_keypoints=num_keypoints)
    return np.array(a["keypoints"]).reshape(-1, 3), a


@pytest.mark.parametrize("visible, expected", [
    ((True, True), [(22, 32, 2), (42, 32, 2)]),    # both visible: as defined
    ((True, False), [(22, 32, 2), (42, 32, 1)]),   # only kp1: as defined
    ((False, True), [(42, 32, 2), (22, 32, 1)]),   # only kp2: swapped, kp1 is the visible one
    ((False, False), [(22, 32, 1), (42, 32, 1)]),  # neither: as defined
])
def test_symmetric_swap_only_when_kp1_is_hidden_and_kp2_visible(visible, expected):
    kp, a = _annotate("cylinder", visible)
    assert kp.tolist() == [list(map(float, e)) for e in expected]
    assert a["num_keypoints"] == 2
    # the 3D keypoints follow the swap
    X = np.array(a["keypoints_3d"]).reshape(-1, 3)
    assert X[0, 0] == pytest.approx(0.1 if expected[0][0] == 42 else -0.1)


def test_no_swap_for_complex_types():
    kp, _ = _annotate("can", (False, True))
    assert kp[:, 2].tolist() == [1, 2] and kp[0, 0] == 22


def test_padding_and_out_of_frame():
    kp, a = _annotate("can", (True, True), num_keypoints=4)
    assert kp[2:, 2].tolist() == [0, 0]  # padding at the origin's projection: (32, 32)
    assert kp[2:, :2].tolist() == [[32.0, 32.0], [32.0, 32.0]]
    assert a["num_keypoints"] == 2
    inst, depth = _render((True, True))
    far = KP + [[-0.5, 0, 0], [0, 0, 0]]  # kp1 projects to u = -28: out of frame, v = 1
    a = annotate_object(defn=default_catalog()["can"], category_id=1, instance_id=1, ann_id=1,
                        image_id=0, vertices=KP, keypoints=far, pose=IDENTITY, K=K, world_to_camera=T,
                        instances=inst, depth=depth, num_keypoints=2)
    assert a["keypoints"][:3] == [-28.0, 32.0, 1] and a["keypoints"][5] == 2


def test_boxes_from_the_mask():
    _, a = _annotate("cylinder", (True, False))
    assert a["bbox"] == [18.0, 28.0, 29.0, 9.0]  # the band, less nothing: the patch is instance 2
    assert a["area"] == 29 * 9 - 25


@pytest.mark.parametrize("surface_depth, owner, flag", [
    (0.975, 1, 2),   # its own surface 25 mm in front of a keypoint 30 mm inside: visible
    (1.0, 1, 2),     # at the keypoint's depth
    (1.005, 1, 2),   # within the tolerance behind it
    (0.962, 1, 1),   # its own body 38 mm in front: more than its own part (30 + 6 mm)
    (0.975, 2, 1),   # another object's surface in front of it
])
def test_interior_keypoint_visibility(surface_depth, owner, flag):
    """A keypoint 30 mm inside its object (say on a bottle's axis): visible where the image
    shows its own object and the surface there is no more than 30 mm (+ tolerance) in front."""
    inst = np.zeros((SIZE, SIZE), np.uint8)
    depth = np.full((SIZE, SIZE), 2.0)
    inst[20:45, 10:55], depth[20:45, 10:55] = 1, 1.0
    inst[29:36, 19:26], depth[29:36, 19:26] = owner, surface_depth  # around kp1's pixel (22, 32)
    a = annotate_object(defn=default_catalog()["bottle"], category_id=1, instance_id=1, ann_id=1,
                        image_id=0, vertices=KP, keypoints=KP, pose=IDENTITY, K=K, world_to_camera=T,
                        instances=inst, depth=depth, num_keypoints=2,
                        keypoint_depths=np.array([0.03, 0.03]))
    assert a["keypoints"][2] == flag and a["keypoints"][5] == 2
