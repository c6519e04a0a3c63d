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
    ({"format": "rectangles", "grasps": [{"image_id": "FIRST", "center": [1, 1], "angle": 0, "opening": 500,
                                          "jaw": 1, "score": 1}]}, "wider than the gripper's 0.085 m stroke"),
    ({"format": "poses", "grasps": [{"image_id": "FIRST", "translation": [0, 0, 1],
                                     "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 2]], "width": 0.05,
                                     "score": 1}]}, "grasp 0: rotation is not a rotation"),
    ({"format": "poses", "grasps": [{"image_id": "FIRST", "translation": [0, 0, 1],
                                     "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, -1]], "width": 0.05,
                                     "score": 1}]}, "grasp 0: rotation is not a rotation"),  # a reflection
    ({"format": "poses", "grasps": [{"image_id": "FIRST", "translation": [0, 0, 1],
                                     "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "width": 0.2,
                                     "score": 1}]}, "width 0.2 m is wider than the gripper's 0.085 m stroke"),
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
