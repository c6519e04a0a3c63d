"""grasp-eval on a grasp planner's file (issue 42, part 2): planar rectangles and 6-DoF poses in
the camera frame, checked as untrusted input, tried with the protocol's gripper; a pose is the
rectangle's world pose written in GraspNet-1Billion's camera-frame convention (converted here,
independently of the evaluator) and gives the same fingers, so the two conventions agree."""

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from graspme_bench.cli import cli
from graspme_bench.dataset.layout import read_image
from graspme_bench.grasp.evaluate import grasp_eval
from graspme_bench.grasp.geometry import Camera, depth_at, grasp_pose
from graspme_bench.grasp.gripper import DEFAULT

SCENES = 2


def _images(subset):
    coco = json.loads((subset / "annotations.json").read_bytes())
    ims = sorted(coco["images"], key=lambda im: im["id"])[:SCENES]
    return coco, ims


def _rectangles(subset):
    """A rectangle at the middle of each true manifold, closing across it, 1 px open."""
    coco, ims = _images(subset)
    ids = {im["id"] for im in ims}
    out = []
    for a in coco["annotations"]:
        if a["image_id"] not in ids:
            continue
        kp = np.asarray(a["keypoints"], float).reshape(-1, 3)[:2, :2]
        d = kp[1] - kp[0]
        if np.linalg.norm(d) < 1e-6:
            continue
        d /= np.linalg.norm(d)
        closing = (d[1], -d[0])
        out.append({"image_id": a["image_id"], "center": [float(v) for v in kp.mean(axis=0)],
                    "angle": math.degrees(math.atan2(closing[1], closing[0])), "opening": 1.0, "jaw": 1.0,
                    "score": 0.9})
    return out


def _as_pose(subset, im, rect):
    """The world pose the protocol makes of `rect`, in the camera frame, GraspNet's columns."""
    cam = Camera(np.asarray(im["K"], float), np.asarray(im["world_to_camera"], float))
    depth = np.asarray(read_image(subset, im["depth_file"]), dtype=np.float64) * im["depth_scale"] / 1000.0
    uv = np.asarray(rect["center"])
    a = math.radians(rect["angle"])
    jaw = np.array([-math.sin(a), math.cos(a)])
    z = float(depth_at(depth, uv[None])[0])
    pose = grasp_pose(cam, uv, jaw, z, "top", gripper=DEFAULT, depth_image=depth)
    R, t = cam.world_to_camera[:3, :3], cam.world_to_camera[:3, 3]
    closing, approach = R @ pose.rotation[:, 0], R @ pose.rotation[:, 2]
    rot = np.column_stack([approach, closing, np.cross(approach, closing)])
    return {"image_id": rect["image_id"], "translation": (R @ pose.position + t).tolist(),
            "rotation": rot.tolist(), "width": 0.05, "score": rect["score"]}


def test_rectangles_and_the_same_grasps_as_poses_give_the_same_trials(simple_ds, tmp_path):
    rects = _rectangles(simple_ds)
    rect_file = tmp_path / "rects.json"
    rect_file.write_text(json.dumps({"format": "rectangles", "grasps": rects}))
    r = grasp_eval(rect_file, simple_ds, grasps_per_object=1, scenes=SCENES, log=lambda m: None)
    assert r["predictions"]["kind"] == "rectangles"
    mine = [t for t in r["trials"] if t["method"] == "predictions"]
    assert mine and any(t["held"] for t in mine)
    on_object = [t for t in mine if "grasp" in t and not t.get("off_object")]
    assert len(on_object) >= len(rects) // 2  # most manifold middles show their object

    coco, ims = _images(simple_ds)
    by_id = {im["id"]: im for im in ims}
    poses = [_as_pose(simple_ds, by_id[g["image_id"]], g) for g in rects]
    pose_file = tmp_path / "poses.json"
    pose_file.write_text(json.dumps({"format": "poses", "grasps": poses}))
    p = grasp_eval(pose_file, simple_ds, grasps_per_object=1, scenes=SCENES, log=lambda m: None)
    theirs = {t["grasp"]: t for t in p["trials"] if t["method"] == "predictions" and "grasp" in t}
    compared = 0
    for t in on_object:
        if "fingers_uv" not in t:
            continue
        q = theirs[t["grasp"]]
        assert q["annotation_id"] == t["annotation_id"]  # attributed to the same object
        assert np.allclose(q["fingers_uv"], t["fingers_uv"], atol=1e-3)  # the same pose
        assert (q["held"], q["collided"]) == (t["held"], t["collided"])
        compared += 1
    assert compared >= 3
    # the truth's and random's trials do not depend on what the planner proposed
    same = lambda rep: [t for t in rep["trials"] if t["method"] != "predictions"]  # noqa: E731
    strip = lambda ts: [{k: v for k, v in t.items() if k != "matched"} for t in ts]  # noqa: E731
    assert strip(same(r)) == strip(same(p))


def test_a_grasp_on_no_object_fails_and_an_object_without_one_fails(simple_ds, tmp_path):
    coco, ims = _images(simple_ds)
    im = ims[0]
    seg = np.asarray(read_image(simple_ds, im["segmentation_file"]))
    ys, xs = np.nonzero(seg == 0)
    table = [float(xs[0]) + 0.5, float(ys[0]) + 0.5]
    rect = {"image_id": im["id"], "center": table, "angle": 0.0, "opening": 1.0, "jaw": 1.0, "score": 1.0}
    f = tmp_path / "off.json"
    f.write_text(json.dumps({"format": "rectangles", "grasps": [rect]}))
    r = grasp_eval(f, simple_ds, grasps_per_object=1, scenes=1, log=lambda m: None)
    mine = [t for t in r["trials"] if t["method"] == "predictions"]
    off = [t for t in mine if t.get("off_object")]
    assert len(off) == 1 and not off[0]["held"] and off[0]["grasp"] == 0
    rest = [t for t in mine if not t.get("off_object")]
    assert rest and all(t["unmatched"] and not t["held"] for t in rest)  # no grasp on any object
    pred = r["methods"]["predictions"]
    assert pred["overall"]["trials"] == len(mine) and pred["overall"]["held"] == 0
    assert pred["matched"]["trials"] == 0


BAD = [
    ({"format": "boxes", "grasps": []}, "format 'boxes' is not one of"),
    ({"format": "rectangles", "grasps": [{"image_id": 17, "center": [1, 1], "angle": 0, "opening": 1,
                                          "jaw": 1, "score": 1}]}, "grasp 0: image_id 17 is not an image"),
    ({"format": "rectangles", "grasps": [{"image_id": "FIRST", "center": [1, 1], "angle": 0, "opening": 1,
                                          "score": 1}]}, "grasp 0: missing field 'jaw'"),
    ({"format": "cornell", "grasps": [{"image_id": "FIRST", "corners": [[1, 1], [2, 2], [3, 3]],
                                       "score": 1}]}, "grasp 0: corners must be four [x, y] points"),
    ({"format": "cornell", "grasps": [{"image_id": "FIRST", "corners": [[1, 1], [1, 1], [3, 3], [4, 4]],
                                       "score": 1}]}, "p0 -> p1 (the opening)"),
    ({"format": "graspnet", "grasps": [{"image_id": "FIRST", "array": [1] * 16}]},
     "grasp 0: array must be graspnetAPI's 17 numbers"),
    ({"format": "poses", "grasps": [{"image_id": "FIRST", "translation": [0, 0, 1], "depth": "deep",
                                     "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "width": 0.05,
                                     "score": 1}]}, "grasp 0: depth must be a finite number"),
    ({"format": "poses", "grasps": [{"image_id": "FIRST", "translation": [0, 0, 1],
                                     "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 2]], "width": 0.05,
                                     "score": 1}]}, "grasp 0: rotation is not a rotation"),
    ({"format": "poses", "grasps": [{"image_id": "FIRST", "translation": [0, 0, 1],
                                     "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, -1]], "width": 0.05,
                                     "score": 1}]}, "grasp 0: rotation is not a rotation"),  # a reflection
]


@pytest.mark.parametrize("value, message", BAD)
def test_a_bad_grasp_file_gets_one_line(simple_ds, tmp_path, value, message):
    coco, ims = _images(simple_ds)
    text = json.dumps(value).replace('"FIRST"', str(ims[0]["id"]))
    f = tmp_path / "bad.json"
    f.write_text(text)
    r = CliRunner().invoke(cli, ["grasp-eval", str(f), "--data", str(simple_ds), "--scenes", "1", "--quiet",
                                 "--workers", "1"])
    lines = [x for x in r.output.splitlines() if x.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and message in lines[0], r.output


def test_a_nan_in_a_grasp_file_gets_one_line(simple_ds, tmp_path):
    coco, ims = _images(simple_ds)
    f = tmp_path / "nan.json"
    f.write_text('{"format": "rectangles", "grasps": [{"image_id": ' + str(ims[0]["id"])
                 + ', "center": [NaN, 1], "angle": 0, "opening": 1, "jaw": 1, "score": 1}]}')
    r = CliRunner().invoke(cli, ["grasp-eval", str(f), "--data", str(simple_ds), "--quiet"])
    assert r.exit_code == 2 and "NaN" in r.output and len(r.output.strip().splitlines()) == 1



# -- GraspNet's rows and depth, Cornell's corners, impossible grasps ---------------------------

def _graspnet_tips(t, R, width, depth):
    """Where graspnetAPI's gripper model (utils.plot_gripper_pro_max) puts the fingertips' inner
    edges, written from its conventions alone: in the grasp frame the fingers' boxes run along
    x (R's first column, the approach) from -(depth_base + finger_width) to `depth`, and their
    inner faces are at y = -width / 2 and +width / 2 (R's second column); points map as
    R @ p + t."""
    R, t = np.asarray(R, float), np.asarray(t, float)
    return [R @ np.array([depth, -width / 2, 0.0]) + t, R @ np.array([depth, width / 2, 0.0]) + t]


def test_a_graspnet_row_puts_the_fingertips_where_graspnetapi_does(simple_ds):
    """A graspnetAPI row (any rotation, depth 0.01-0.04, width up to the stroke) read by our
    reader and made a world pose: our gripper's fingertips (tip_beyond past the closing point
    along the approach, the opening across) are graspnetAPI's, in the camera frame."""
    from graspme_bench.grasp.evaluate import pose_in_world
    from graspme_bench.grasp.planner_grasps import read_grasps

    coco, ims = _images(simple_ds)
    im = ims[0]
    cam = Camera(np.asarray(im["K"], float), np.asarray(im["world_to_camera"], float))
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        R = q * np.sign(np.linalg.det(q))  # a rotation
        t = [float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-0.1, 0.1)), float(rng.uniform(0.4, 0.8))]
        width, depth = float(rng.uniform(0.01, 0.085)), float(rng.uniform(0.01, 0.04))
        row = [0.7, width, 0.02, depth, *R.reshape(-1).tolist(), *t, 5.0]
        _, (g,) = read_grasps({"format": "graspnet", "grasps": [{"image_id": im["id"], "array": row}]},
                              {im["id"]: im}, simple_ds, DEFAULT.opening, DEFAULT.finger_length)
        assert g.impossible is None and g.score == 0.7
        pose = pose_in_world(g, cam)
        tip = pose.position + DEFAULT.tip_beyond * pose.rotation[:, 2]  # ours: columns closing, jaw, approach
        ours = [tip - pose.rotation[:, 0] * width / 2, tip + pose.rotation[:, 0] * width / 2]
        Rc, tc = cam.world_to_camera[:3, :3], cam.world_to_camera[:3, 3]
        ours_cam = [Rc @ p + tc for p in ours]
        theirs = _graspnet_tips(t, R, width, depth)
        assert np.allclose(ours_cam, theirs, atol=1e-9), (ours_cam, theirs)
        # the same pose as a `poses` record with graspnetAPI's depth: the same grasp
        _, (p,) = read_grasps({"format": "poses", "grasps": [{"image_id": im["id"], "translation": t,
                                                               "rotation": R.tolist(), "width": width,
                                                               "depth": depth, "score": 0.7}]},
                              {im["id"]: im}, simple_ds, DEFAULT.opening, DEFAULT.finger_length)
        assert np.allclose(pose_in_world(p, cam).position, pose.position, atol=1e-12)
    # without a depth the translation is the closing point (1 cm short of the fingertips)
    bare = {"image_id": im["id"], "translation": t, "rotation": R.tolist(), "width": width, "score": 1}
    _, (p,) = read_grasps({"format": "poses", "grasps": [bare]}, {im["id"]: im}, simple_ds, DEFAULT.opening,
                          DEFAULT.finger_length)
    assert np.allclose(Rc @ pose_in_world(p, cam).position + tc, t, atol=1e-12)


def _cornell_corners(rect):
    """A rectangle's four corners in Cornell's order as ggcnn's `Grasp.as_gr` writes them: p0 and
    p1 the two ends of the opening (p0 -> p1 along the closing direction) moved half the jaw to
    one side, p2 and p3 the same ends moved to the other side (written independently of the
    reader)."""
    a = math.radians(rect["angle"])
    c, d = np.asarray(rect["center"], float), np.array([math.cos(a), math.sin(a)])
    side = np.array([-d[1], d[0]]) * rect["jaw"] / 2
    g1, g2 = c - d * rect["opening"] / 2, c + d * rect["opening"] / 2
    return [(g1 - side).tolist(), (g2 - side).tolist(), (g2 + side).tolist(), (g1 + side).tolist()]


def test_cornell_corners_are_the_same_grasps_as_their_rectangles(simple_ds, tmp_path):
    rects = [dict(r, opening=6.0, jaw=3.0) for r in _rectangles(simple_ds)]
    corners = [{"image_id": r["image_id"], "corners": _cornell_corners(r), "score": r["score"]}
               for r in rects]
    files = {}
    for fmt, grasps in (("rectangles", rects), ("cornell", corners)):
        files[fmt] = tmp_path / f"{fmt}.json"
        files[fmt].write_text(json.dumps({"format": fmt, "grasps": grasps}))
    r = grasp_eval(files["rectangles"], simple_ds, grasps_per_object=1, scenes=1, log=lambda m: None)
    c = grasp_eval(files["cornell"], simple_ds, grasps_per_object=1, scenes=1, log=lambda m: None)
    assert c["predictions"]["kind"] == "rectangles" and c["predictions"]["format"] == "cornell"
    assert "format" not in r["predictions"]
    strip = lambda rep: [{k: (np.round(v, 2).tolist() if k in ("uv", "fingers_uv") else v)  # noqa: E731
                          for k, v in t.items()} for t in rep["trials"]]
    assert strip(r) == strip(c) and any(t["held"] for t in r["trials"] if t["method"] == "predictions")


def test_an_impossible_grasp_fails_as_that_one_grasp(simple_ds, tmp_path):
    """Grasps the gripper cannot execute (a rectangle wider than the stroke at its depth, a pose
    wider than the stroke, a GraspNet row whose fingertips would reach beyond the fingers, a pose
    behind the camera) fail one by one, counted by reason; the file's other grasps are tried."""
    rects = _rectangles(simple_ds)
    coco, ims = _images(simple_ds)
    by_id = {im["id"]: im for im in ims}
    poses = [_as_pose(simple_ds, by_id[g["image_id"]], g) for g in rects]
    wide = dict(poses[1], width=0.2)
    deep = dict(poses[2], depth=0.09)
    behind = dict(poses[3], translation=[0.0, 0.0, -0.5])
    f = tmp_path / "some-impossible.json"
    f.write_text(json.dumps({"format": "poses", "grasps": [poses[0], wide, deep, behind, *poses[4:]]}))
    r = grasp_eval(f, simple_ds, grasps_per_object=1, scenes=SCENES, log=lambda m: None)
    assert r["predictions"]["impossible"] == {"behind the camera": 1, "depth beyond the fingers": 1,
                                              "wider than the stroke": 1}
    mine = {t["grasp"]: t for t in r["trials"] if t["method"] == "predictions" and "grasp" in t}
    reasons = ((1, "wider than the stroke"), (2, "depth beyond the fingers"), (3, "behind the camera"))
    for i, reason in reasons:
        assert mine[i]["impossible"] == reason and not mine[i]["held"]
    assert any(t["held"] for t in mine.values())  # the rest were tried
    opening = dict(rects[0], opening=500.0)  # 500 px: wider than 0.085 m at any depth of the scene
    g = tmp_path / "wide-rectangle.json"
    g.write_text(json.dumps({"format": "rectangles", "grasps": [opening, *rects[1:]]}))
    r = grasp_eval(g, simple_ds, grasps_per_object=1, scenes=SCENES, log=lambda m: None)
    assert r["predictions"]["impossible"] == {"wider than the stroke": 1}


def test_padding_keypoints_never_put_an_object_in_view(part_ds):
    """Which objects are tried is decided by their real keypoints (v > 0) alone: an object whose
    real keypoints lie off the image is left out even when its padding (v = 0) lies inside it."""
    import copy

    from graspme_bench.grasp.evaluate import targets
    from graspme_bench.score.groundtruth import load_ground_truth

    gt = load_ground_truth(part_ds)
    base, base_out = targets(gt, [], 0, True)
    gt = copy.copy(gt)
    gt.coco = copy.deepcopy(gt.coco)
    victim = next(a for a in gt.coco["annotations"]
                  if 0 < sum(v > 0 for v in a["keypoints"][2::3]) < len(a["keypoints"]) // 3
                  and a["image_id"] in base and any(t.annotation_id == a["id"] for t in base[a["image_id"]]))
    kp = np.asarray(victim["keypoints"], float).reshape(-1, 3)
    real = kp[:, 2] > 0
    kp[real, :2] = [-400.0, -300.0]  # the real ones far off the image (a line there shows nothing)
    kp[~real, :2] = [20.0, 20.0]  # the padding inside it
    victim["keypoints"] = kp.reshape(-1).tolist()
    after, out = targets(gt, [], 0, True)
    assert out == base_out + 1
    assert not any(t.annotation_id == victim["id"] for t in after.get(victim["image_id"], []))
