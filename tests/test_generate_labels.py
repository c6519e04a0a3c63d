"""Labels of generated scenes, checked against the geometry: the written depth and
segmentation images, the camera matrices in the annotations, and (independently of the render)
pybullet ray casts through the rebuilt scenes."""

import json

import numpy as np
import pyarrow.parquet as pq
import pybullet as pb
import pytest
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO

from graspme_bench.dataset.layout import scene_index
from graspme_bench.objects.catalog import default_catalog
from graspme_bench.objects.instance import build_instance
from graspme_bench.sim.physics import Pose, Simulator
from tests.helpers import load_coco, read_png

TOL = 0.006  # the visibility depth tolerance, metres


def _annotated(ds):
    coco = load_coco(ds)
    cats = {c["id"]: c for c in coco["categories"]}
    images = {im["id"]: im for im in coco["images"]}
    return coco, cats, images


def test_pycocotools_loads_and_k(part_ds, simple_ds, unseen_ds):
    for ds, k in ((part_ds, 10), (simple_ds, 2), (unseen_ds, 10)):
        c = COCO(str(ds / "annotations.json"))
        assert len(c.getImgIds()) > 0 and len(c.getAnnIds()) > 0
        for a in c.loadAnns(c.getAnnIds()):
            assert len(a["keypoints"]) == 3 * k
            assert a["num_keypoints"] == sum(1 for v in a["keypoints"][2::3] if v > 0)
            assert a["iscrowd"] == 0
        for cat in c.loadCats(c.getCatIds()):
            assert cat["supercategory"] == "object" and len(cat["keypoints"]) == k


def test_split_object_sets(part_ds, unseen_ds, simple_ds):
    part = {o["type"] for o in pq.read_table(part_ds / "objects.parquet").to_pylist()}
    unseen = {o["type"] for o in pq.read_table(unseen_ds / "objects.parquet").to_pylist()}
    simple = {o["type"] for o in pq.read_table(simple_ds / "objects.parquet").to_pylist()}
    assert not part & {"apple", "guitar", "maglite"}
    assert unseen <= {"apple", "guitar", "maglite"}
    assert simple <= {"cuboid", "cylinder", "capsule"}
    for ds in (part_ds, unseen_ds, simple_ds):  # category = the object's type
        coco, cats, _ = _annotated(ds)
        objs = {o["annotation_id"]: o for o in pq.read_table(ds / "objects.parquet").to_pylist()}
        for a in coco["annotations"]:
            assert cats[a["category_id"]]["name"] == objs[a["id"]]["type"]


@pytest.mark.parametrize("which", ["part_ds", "simple_ds"])
def test_masks_boxes_areas_match_segmentation_png(which, request):
    ds = request.getfixturevalue(which)
    coco, _, images = _annotated(ds)
    objs = pq.read_table(ds / "objects.parquet").to_pylist()
    for im in coco["images"]:
        seg = read_png(ds / im["segmentation_file"])
        assert seg.shape == (im["height"], im["width"])
        anns = [a for a in coco["annotations"] if a["image_id"] == im["id"]]
        ids = {a["segmentation_id"] for a in anns}
        for o in (o for o in objs if o["scene_index"] == scene_index(im["id"])):
            assert o["visible_pixels"] == int((seg == o["instance_id"]).sum())
            assert (o["annotation_id"] >= 0) == (o["visible_pixels"] > 0)
        assert ids == set(np.unique(seg)) - {0}  # no visible object lacks an annotation
        for a in anns:
            m = seg == a["segmentation_id"]
            assert (mask_utils.decode(a["segmentation"]).astype(bool) == m).all()
            ys, xs = np.nonzero(m)
            assert a["area"] == m.sum()
            assert a["bbox"] == [xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1]


@pytest.mark.parametrize("which", ["part_ds", "simple_ds", "unseen_ds"])
def test_keypoints_project_and_visibility_matches_depth(which, request):
    ds = request.getfixturevalue(which)
    coco, cats, images = _annotated(ds)
    depth_inside = _depths_inside(ds)
    counts = {1: 0, 2: 0}
    for a in coco["annotations"]:
        im = images[a["image_id"]]
        K, T = np.array(im["K"]), np.array(im["world_to_camera"])
        depth = read_png(ds / im["depth_file"]).astype(np.float64) * im["depth_scale"] / 1000.0
        seg = read_png(ds / im["segmentation_file"])
        kp = np.array(a["keypoints"], dtype=np.float64).reshape(-1, 3)
        X = np.array(a["keypoints_3d"]).reshape(-1, 3)
        cam = X @ T[:3, :3].T + T[:3, 3]
        uv = (cam @ K.T)[:, :2] / cam[:, 2:3]
        assert np.abs(uv - kp[:, :2]).max() < 2e-3  # stored x, y are the projections
        k = cats[a["category_id"]]["num_object_keypoints"]
        assert (kp[k:, 2] == 0).all() and (kp[:k, 2] > 0).all()
        for (u, v, f), z, di in zip(kp[:k], cam[:k, 2], depth_inside[a["id"]], strict=True):
            inside = 0 <= u < im["width"] and 0 <= v < im["height"] and z > 0
            counts[int(f)] += 1
            # Where its visible surface may lie: for a surface keypoint (di = 0) within the
            # tolerance of it; an interior one is seen through its own part, which may run further
            # in front than di (the ray's entry is checked against ray casts below).
            lo, hi = (z - TOL if di == 0 else 0.0), z + TOL
            if f == 2:
                assert inside
                x, y = int(u), int(v)
                win = (slice(max(y - 1, 0), y + 2), slice(max(x - 1, 0), x + 2))
                own = ((seg[win] == a["segmentation_id"]) & (depth[win] >= lo - 1e-4)
                       & (depth[win] <= hi + 1e-4))
                assert own.any(), "a visible keypoint must show its own object at its depth"
            elif inside and di == 0:
                x, y = int(u), int(v)
                hidden = seg[y, x] != a["segmentation_id"] or not lo + 1e-4 <= depth[y, x] <= hi - 1e-4
                assert hidden, "a keypoint flagged hidden must be hidden in the depth buffer"
    assert counts[1] > 0 and counts[2] > 0


def _depths_inside(ds) -> dict[int, np.ndarray]:
    """Per annotation id: how far inside its object each keypoint lies (0 on the surface), from
    the instance rebuilt from the index (tests/test_objects.py checks it against trimesh)."""
    cat = default_catalog()
    out = {}
    for o in pq.read_table(ds / "objects.parquet").to_pylist():
        if o["annotation_id"] >= 0:
            out[o["annotation_id"]] = build_instance(cat[o["type"]], json.loads(o["params"])).keypoint_depths
    return out


def test_padding_keypoints_at_the_object_origin(part_ds):
    coco, cats, images = _annotated(part_ds)
    objs = {o["annotation_id"]: o for o in pq.read_table(part_ds / "objects.parquet").to_pylist()}
    for a in coco["annotations"]:
        k = cats[a["category_id"]]["num_object_keypoints"]
        origin = np.array(objs[a["id"]]["position"])
        X = np.array(a["keypoints_3d"]).reshape(-1, 3)
        assert np.abs(X[k:] - origin).max() < 1e-6


def test_every_reversible_type_is_ordered_from_the_image(simple_ds, part_ds, unseen_ds):
    """Per reversible type: the first keypoint is the visible end when only one end is (the
    paper's symmetric swap), else the end further left (then higher) in the image; the 3-D
    keypoints, projected with the image's camera, follow the same order."""
    seen: dict[str, set] = {}
    for ds in (simple_ds, part_ds, unseen_ds):
        coco, cats, images = _annotated(ds)
        for a in coco["annotations"]:
            c = cats[a["category_id"]]
            if c["symmetry"] != "reversible":
                continue
            k = c["num_object_keypoints"]
            kp = np.array(a["keypoints"]).reshape(-1, 3)[:k]
            (u0, w0, v0), (u1, w1, v1) = kp[0], kp[-1]
            if (v0 == 2) != (v1 == 2):
                assert v0 == 2, (c["name"], a["id"])
                seen.setdefault(c["name"], set()).add("swap")
            else:
                assert (u0, w0) <= (u1, w1), (c["name"], a["id"])
                seen.setdefault(c["name"], set()).add("left")
            im = images[a["image_id"]]
            X = np.array(a["keypoints_3d"]).reshape(-1, 3)[[0, k - 1]]
            cam = X @ np.array(im["world_to_camera"])[:3, :3].T + np.array(im["world_to_camera"])[:3, 3]
            uv = cam @ np.array(im["K"]).T
            uv = uv[:, :2] / uv[:, 2:]
            assert np.abs(uv - kp[[0, -1], :2]).max() < 1e-3
    assert set(seen) == {"cuboid", "cylinder", "capsule", "can", "apple"}, seen
    assert sum("left" in cases for cases in seen.values()) >= 3, seen  # both cases occur
    assert sum("swap" in cases for cases in seen.values()) >= 3, seen


def _rebuild(sim, ds, scene_index):
    objs = [o for o in pq.read_table(ds / "objects.parquet").to_pylist() if o["scene_index"] == scene_index]
    scene = [s for s in pq.read_table(ds / "scenes.parquet").to_pylist() if s["index"] == scene_index][0]
    cat = default_catalog()
    sim.reset()
    sim.add_table(scene["table_size"], scene["table_size"], 0.05, (0.5, 0.5, 0.5, 1))
    bodies, insts = {}, {}
    for o in objs:
        inst = build_instance(cat[o["type"]], json.loads(o["params"]))
        pose = Pose(tuple(o["position"]), tuple(o["orientation"]))
        # Static bodies with no inertial offset: pybullet's rayTest misplaces a compound mesh
        # shape on a body whose centre of mass is offset (its contacts and AABB are right).
        col = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(sim._collision_file(inst)),
                                      physicsClientId=sim.client)
        bodies[o["instance_id"]] = pb.createMultiBody(0, col, -1, list(pose.position),
                                                      list(pose.orientation), physicsClientId=sim.client)
        insts[o["instance_id"]] = (inst, pose)
    return scene, objs, bodies, insts


def _ray_sees(sim, eye, x, body, forward, inside=0.0, probe=None):
    """Is `x` (a point on `body`'s surface, or `inside` m within it) seen? The ray from `eye`
    must meet `body` first. A surface point must lie no more than the tolerance behind where it
    meets it (and not more than 1 cm before); an interior point must be reached from there
    without leaving the body: points along the way inside it, asked with a probe sphere (pybullet's
    collision geometry: independent of the labels' own mesh arithmetic)."""
    d = x - eye
    end = x + 0.02 * d / np.linalg.norm(d)  # a little past the point
    hit = pb.rayTest(eye.tolist(), end.tolist(), physicsClientId=sim.client)[0]
    ahead = float((x - np.array(hit[3])) @ forward)  # depth of x behind the surface hit
    if hit[0] != body or ahead <= -0.01:
        return False
    if inside <= 0 or ahead <= TOL:
        return ahead <= TOL
    start = np.array(hit[3])
    for s in np.linspace(0.0, 1.0, 12)[1:-1]:
        pb.resetBasePositionAndOrientation(probe, (start + s * (x - start)).tolist(), [0, 0, 0, 1],
                                           physicsClientId=sim.client)
        near = pb.getClosestPoints(probe, body, distance=0.002, physicsClientId=sim.client)
        if not near or min(c[8] for c in near) > -0.0005:  # the probe (1 mm) not sunk in the body
            return False
    return True


@pytest.mark.parametrize("which", ["part_ds", "simple_ds"])
def test_visibility_agrees_with_ray_casts(which, request):
    """Independent of the render: cast rays from the camera to each in-frame keypoint through
    the rebuilt scene's collision geometry. Where the answer is the same for the keypoint and
    for the centres of its pixel and the 8 around it (not a silhouette case, which the labels may decide
    either way), v = 2 must mean the keypoint is the first thing the ray meets, or (an interior
    keypoint) the ray reaches it through its object from where it first meets it."""
    ds = request.getfixturevalue(which)
    coco, cats, images = _annotated(ds)
    depth_inside = _depths_inside(ds)
    agree = total = ambiguous = 0
    with Simulator() as sim:
        for im in coco["images"]:
            scene, objs, bodies, _ = _rebuild(sim, ds, scene_index(im["id"]))
            ball = pb.createCollisionShape(pb.GEOM_SPHERE, radius=0.001, physicsClientId=sim.client)
            probe = pb.createMultiBody(0, ball, -1, [0, 0, 5], physicsClientId=sim.client)
            eye = np.array(scene["camera_eye"])
            T, f = np.array(im["world_to_camera"]), np.array(im["K"])[0, 0]
            right, down = T[0, :3], T[1, :3]
            for a in (a for a in coco["annotations"] if a["image_id"] == im["id"]):
                k = cats[a["category_id"]]["num_object_keypoints"]
                kp = np.array(a["keypoints"]).reshape(-1, 3)[:k]
                X = np.array(a["keypoints_3d"]).reshape(-1, 3)[:k]
                body = bodies[a["segmentation_id"]]
                for (u, v, flag), x, di in zip(kp, X, depth_inside[a["id"]], strict=True):
                    if not (0 <= u < im["width"] and 0 <= v < im["height"]):
                        continue
                    px = (T[:3, :3] @ x + T[:3, 3])[2] / f  # one pixel at the keypoint's depth
                    # The keypoint itself and the centres of its pixel and of the 8 around it:
                    # the samples the label's rule may look at (annotate.keypoint_visibility).
                    offsets = [(0.0, 0.0)] + [(np.floor(u) + 0.5 + du - u, np.floor(v) + 0.5 + dv - v)
                                              for du in (-1, 0, 1) for dv in (-1, 0, 1)]
                    answers = {_ray_sees(sim, eye, x + (ou * right + ov * down) * px, body, T[2, :3], di,
                                         probe)
                               for ou, ov in offsets}
                    if len(answers) > 1:
                        ambiguous += 1
                        continue
                    agree += answers.pop() == (flag == 2)
                    total += 1
    assert total > 20
    assert ambiguous < total  # most keypoints are not on a silhouette
    assert agree / total >= 0.95, (agree, total, ambiguous)


@pytest.mark.parametrize("which", ["part_ds", "simple_ds"])
def test_every_object_rests_on_the_table(which, request):
    ds = request.getfixturevalue(which)
    scenes = {s["index"]: s for s in pq.read_table(ds / "scenes.parquet").to_pylist()}
    cat = default_catalog()
    for o in pq.read_table(ds / "objects.parquet").to_pylist():
        inst = build_instance(cat[o["type"]], json.loads(o["params"]))
        world = Pose(tuple(o["position"]), tuple(o["orientation"])).apply(inst.vertices)
        half = scenes[o["scene_index"]]["table_size"] / 2
        assert world[:, 2].min() > -0.004, "sunk into the table"
        assert abs(world[:, 0].mean()) < half and abs(world[:, 1].mean()) < half
    for s in scenes.values():
        assert s["settle_steps"] < 1440 and s["attempts"] >= 1


def test_index_digests_match_files(part_ds):
    import hashlib

    for s in pq.read_table(part_ds / "scenes.parquet").to_pylist():
        for key in ("rgb", "depth", "segmentation"):
            data = (part_ds / s[f"{key}_file"]).read_bytes()
            assert hashlib.sha256(data).hexdigest() == s[f"{key}_sha256"]
    meta = pq.read_schema(part_ds / "scenes.parquet").metadata[b"graspme_bench"]
    prov = json.loads(meta)
    assert prov["split"] == "part" and prov["renderer"] == "tiny" and prov["pybullet_version"] == "3.2.7"
