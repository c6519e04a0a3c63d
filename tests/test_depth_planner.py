"""The `depth-planner` baseline reads depth alone; its output is checked against what the labels
say (which it never reads): the table lifts to height 0, its grasp centres lie on objects, its
openings fit the gripper, and grasp-eval takes its file."""

import json

import numpy as np

from graspme_bench.baselines import registry
from graspme_bench.baselines.depth_planner import STROKE, blob_rectangles, heights
from graspme_bench.dataset.layout import read_image
from graspme_bench.grasp.planner_grasps import read_grasps


def test_the_table_lifts_to_height_zero_and_objects_above_it(part_ds):
    coco = json.loads((part_ds / "annotations.json").read_bytes())
    for im in coco["images"][:3]:
        depth = np.asarray(read_image(part_ds, im["depth_file"]), dtype=np.float64) * im["depth_scale"] / 1000
        seg = np.asarray(read_image(part_ds, im["segmentation_file"]))
        h = heights(depth, np.asarray(im["K"], float), np.asarray(im["world_to_camera"], float))
        table = (seg == 0) & (depth < im["far"] * 0.999)
        assert np.abs(h[table]).max() < 0.003  # the depth PNG's millimetres, on the table top z = 0
        assert np.median(h[seg > 0]) > 0.01


def test_rectangles_close_across_the_blob_axis():
    angle = np.radians(30)
    along = np.array([np.cos(angle), np.sin(angle)])
    u, v = np.meshgrid(np.arange(-30, 30, 0.5), np.arange(-4, 4, 0.5))
    pts = 100 + u.reshape(-1, 1) * along + v.reshape(-1, 1) * np.array([-along[1], along[0]])
    rects = blob_rectangles(pts, 0.001)
    assert len(rects) == 3 and rects[0]["score"] > rects[1]["score"] > rects[2]["score"]
    for r in rects:
        a = np.radians(r["angle"])
        assert abs(np.cos(a) * along[0] + np.sin(a) * along[1]) < 1e-6  # closing across the axis
        assert abs(r["opening"] - (8 + 4)) < 0.6 and r["opening"] * 0.001 < STROKE


def test_the_planner_grasps_objects_it_has_never_been_told_of(part_ds):
    coco = json.loads((part_ds / "annotations.json").read_bytes())
    rects = registry.run("depth-planner", part_ds, {"scenes": 3})
    by_id = {im["id"]: im for im in coco["images"]}
    assert {r["image_id"] for r in rects} <= set(sorted(by_id)[:3]) and rects
    on = 0
    for r in rects:
        im = by_id[r["image_id"]]
        seg = np.asarray(read_image(part_ds, im["segmentation_file"]))
        x, y = (int(c) for c in r["center"])
        on += seg[y, x] > 0
    assert on == len(rects)  # every centre is a blob pixel, and blobs are objects
    images = {im["id"]: im for im in coco["images"]}
    kind, grasps = read_grasps({"format": "rectangles", "grasps": rects}, images, part_ds, STROKE)
    assert kind == "rectangles" and len(grasps) == len(rects)
