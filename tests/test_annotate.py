"""annotate_object on constructed renders: a camera at the origin looking along +z, hand-painted
segmentation and depth, so that every visibility case (and the symmetric swap's condition) is
set up on purpose rather than hoped for in generated scenes."""

import numpy as np
import pytest

from graspme_bench.annotate import annotate_object, own_view
from graspme_bench.objects import meshes
from graspme_bench.objects.catalog import default_catalog
from graspme_bench.sim.physics import Pose

SIZE = 64
K = np.array([[100.0, 0, 32], [0, 100.0, 32], [0, 0, 1]])
T = np.eye(4)  # world = OpenCV camera frame
KP = np.array([[-0.1, 0.0, 0.0], [0.1, 0.0, 0.0]])  # object frame; they project to (22, 32), (42, 32)
IDENTITY = Pose((0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0))  # the object 1 m in front of the camera


def _slab(front: float = 0.0, back: float = 0.02):
    """The object's mesh (object frame): a bar through both keypoints, its face towards the
    camera `front` m behind them (negative: in front of them) and its back at `back`."""
    m = meshes.box((0.26, 0.03, back - front))
    v = m.vertices + [0.0, 0.0, (front + back) / 2]
    return v, m.faces


SLAB = _slab()  # the keypoints on its front face: surface keypoints in plain view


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


def _annotate(type_name: str, visible, num_keypoints=2, keypoints=KP):
    """`visible`: whether the keypoint drawn at (22, 32) and the one at (42, 32) are uncovered,
    in the order `keypoints` lists them."""
    inst, depth = _render(visible if keypoints[0, 0] < 0 else visible[::-1])
    a = annotate_object(defn=default_catalog()[type_name], category_id=1, instance_id=1, ann_id=1,
                        image_id=0, vertices=SLAB[0], faces=SLAB[1], keypoints=keypoints, pose=IDENTITY, K=K,
                        world_to_camera=T, instances=inst, depth=depth, num_keypoints=num_keypoints)
    return np.array(a["keypoints"]).reshape(-1, 3), a


REVERSIBLE = [n for n, d in default_catalog().items() if d.symmetry == "reversible"]
ORDERED = [n for n, d in default_catalog().items() if d.symmetry == "none"]


@pytest.mark.parametrize("type_name", REVERSIBLE)
@pytest.mark.parametrize("visible, expected", [
    ((True, True), [(22, 32, 2), (42, 32, 2)]),    # both visible: the left one first
    ((True, False), [(22, 32, 2), (42, 32, 1)]),   # only kp1: as defined
    ((False, True), [(42, 32, 2), (22, 32, 1)]),   # only kp2: swapped, kp1 is the visible one
    ((False, False), [(22, 32, 1), (42, 32, 1)]),  # neither: the left one first
])
def test_reversible_types_are_ordered_from_the_image(type_name, visible, expected):
    """The paper's symmetric swap, then left before right, for every reversible type, whichever
    way its definition lists the ends."""
    for kps in (KP, KP[::-1]):
        vis = visible if kps is KP else visible[::-1]  # the same scene: which end is covered
        kp, a = _annotate(type_name, vis, keypoints=kps)
        assert kp.tolist() == [list(map(float, e)) for e in expected], (type_name, kps.tolist())
        assert a["num_keypoints"] == 2
        # the 3D keypoints follow the order
        X = np.array(a["keypoints_3d"]).reshape(-1, 3)
        assert X[0, 0] == pytest.approx(0.1 if expected[0][0] == 42 else -0.1)


@pytest.mark.parametrize("type_name", ORDERED)
def test_types_whose_ends_differ_keep_their_order(type_name):
    for vis in ((False, True), (True, True)):
        kp, _ = _annotate(type_name, vis, keypoints=KP[::-1])
        assert kp[:, 0].tolist() == [42, 22] and kp[:, 2].tolist() == [2 if v else 1 for v in vis]


def test_padding_and_out_of_frame():
    kp, a = _annotate("can", (True, True), num_keypoints=4)
    assert kp[2:, 2].tolist() == [0, 0]  # padding at the origin's projection: (32, 32)
    assert kp[2:, :2].tolist() == [[32.0, 32.0], [32.0, 32.0]]
    assert a["num_keypoints"] == 2
    inst, depth = _render((True, True))
    far = KP + [[-0.5, 0, 0], [0, 0, 0]]  # kp1 projects to u = -28: out of frame, v = 1
    a = annotate_object(defn=default_catalog()["can"], category_id=1, instance_id=1, ann_id=1,
                        image_id=0, vertices=SLAB[0], faces=SLAB[1], keypoints=far, pose=IDENTITY, K=K,
                        world_to_camera=T, instances=inst, depth=depth, num_keypoints=2)
    # kp1 out of frame (v = 1, its projection kept), kp2 visible: the can lists kp2 first
    assert a["keypoints"][:6] == [42.0, 32.0, 2, -28.0, 32.0, 1]


def test_boxes_from_the_mask():
    _, a = _annotate("cylinder", (True, False))
    assert a["bbox"] == [18.0, 28.0, 29.0, 9.0]  # the band, less nothing: the patch is instance 2
    assert a["area"] == 29 * 9 - 25


@pytest.mark.parametrize("surface_depth, owner, flag", [
    (0.97, 1, 2),    # its own surface where the ray enters it, 30 mm in front: visible
    (0.965, 1, 2),   # within the tolerance in front of that
    (1.0, 1, 2),     # at the keypoint's depth (the render's pixel is not the ray)
    (1.005, 1, 2),   # within the tolerance behind it
    (0.962, 1, 1),   # its own surface 8 mm in front of where the ray enters: something else of it
    (0.975, 2, 1),   # another object's surface in front of it
])
def test_interior_keypoint_visibility(surface_depth, owner, flag):
    """Keypoints 30 mm inside a slab whose face is 30 mm in front of them (say on a bottle's
    axis): visible where the image shows their own object, its surface no more than the
    tolerance in front of where the ray through the keypoint enters the object."""
    inst = np.zeros((SIZE, SIZE), np.uint8)
    depth = np.full((SIZE, SIZE), 2.0)
    inst[20:45, 10:55], depth[20:45, 10:55] = 1, 0.97
    inst[29:36, 19:26], depth[29:36, 19:26] = owner, surface_depth  # around kp1's pixel (22, 32)
    v, f = _slab(front=-0.03, back=0.03)
    a = annotate_object(defn=default_catalog()["bottle"], category_id=1, instance_id=1, ann_id=1,
                        image_id=0, vertices=v, faces=f, keypoints=KP, pose=IDENTITY, K=K, world_to_camera=T,
                        instances=inst, depth=depth, num_keypoints=2,
                        keypoint_depths=np.array([0.03, 0.03]))
    assert a["keypoints"][2] == flag and a["keypoints"][5] == 2


EYE = np.zeros(3)


def test_own_view_interior_keypoint_seen_through_its_part_however_long_the_ray_inside():
    """The ray to an interior keypoint enters its object once: visible, however far it runs
    inside (1.2 rule: no more than the keypoint's distance to the nearest surface, which a
    lying apple seen from above exceeds)."""
    v, f = _slab(front=-0.2, back=0.01)  # 200 mm of object in front of a keypoint 10 mm deep
    x = np.array([[0.0, 0.0, 1.0]])
    blocked, entry = own_view(EYE, x, np.array([0.01]), v + [0, 0, 1.0], f)
    assert not blocked[0] and entry[0] == pytest.approx(0.8)


def test_own_view_a_surface_keypoint_behind_its_own_body_is_hidden():
    v, f = _slab(front=-0.05, back=0.0)  # the keypoint on the far face
    blocked, _ = own_view(EYE, np.array([[0.0, 0.0, 1.0]]), np.array([0.0]), v + [0, 0, 1.0], f)
    assert blocked[0]
    v, f = _slab(front=-0.004, back=0.0)  # 4 mm thick: within the tolerance
    blocked, _ = own_view(EYE, np.array([[0.0, 0.0, 1.0]]), np.array([0.0]), v + [0, 0, 1.0], f)
    assert not blocked[0]


def test_own_view_another_part_in_front_hides_the_keypoint():
    """Two parts of one object with air between them (a handle in front of a mug's body): the
    ray leaves the object after the first part and enters again: hidden, surface keypoint or
    interior one. Overlapping parts (no air between) do not hide."""
    body_v, body_f = _slab(front=-0.02, back=0.02)  # the body's face 20 mm in front of x[0]
    handle = meshes.box((0.02, 0.02, 0.01))
    x = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.98]])  # interior, and on the body's face
    inside = np.array([0.02, 0.0])
    # handle 60 mm in front, air between: both hidden; sunk 3 mm into the body: the interior
    # keypoint is seen through it, the face keypoint under it is covered by 7 mm of handle
    for centre, hidden in ((-0.06, [True, True]), (-0.022, [False, True])):
        v = np.concatenate([body_v, handle.vertices + [0.0, 0.0, centre]]) + [0.0, 0.0, 1.0]
        f = np.concatenate([body_f, handle.faces + len(body_v)])
        blocked, _ = own_view(EYE, x, inside, v, f)
        assert blocked.tolist() == hidden, centre
    # and beside the handle, the face keypoint is in plain view
    blocked, _ = own_view(EYE, np.array([[0.05, 0.0, 0.98]]), np.array([0.0]), v, f)
    assert not blocked[0]


@pytest.mark.parametrize("u, v, flag", [(1.6, 1.6, 2), (1.0, 1.0, 2), (1.999, 1.999, 2), (2.0, 2.0, 1),
                                        (2.4, 2.4, 1)])
def test_a_keypoint_is_judged_at_the_pixel_that_contains_it(u, v, flag):
    """COCO's continuous coordinates: (1.6, 1.6) lies in pixel (1, 1), which shows its object at
    its depth (visible), not in (2, 2), the nearest pixel centre, where an occluder stands in
    front of it (hidden)."""
    from graspme_bench.annotate import keypoint_visibility

    instances = np.zeros((4, 4), int)
    depth = np.full((4, 4), 2.0)  # the table, behind
    instances[1, 1], depth[1, 1] = 1, 1.0  # the object's one pixel
    instances[2, 2], depth[2, 2] = 2, 0.5  # something in front
    got = keypoint_visibility(np.array([[u, v]]), np.array([1.0]), 1, instances, depth)
    assert got.tolist() == [flag]
