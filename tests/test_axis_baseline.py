"""The `axis` baseline: keypoints on a mask's principal axis, checked against masks drawn at
known angles (not against the plugin's own output), and as a plugin on generated scenes."""

import json

import numpy as np
import pytest

from graspme_bench.baselines import registry
from graspme_bench.baselines.axis import axis_points
from graspme_bench.errors import GraspmeError
from graspme_bench.score.api import score_records


def _rectangle_pixels(length, width, angle, centre=(100.0, 80.0), step=0.5):
    """Points filling a length x width rectangle, its long side at `angle`."""
    u, v = np.meshgrid(np.arange(-length / 2, length / 2, step) + step / 2,
                       np.arange(-width / 2, width / 2, step) + step / 2)
    along = np.array([np.cos(angle), np.sin(angle)])
    across = np.array([-along[1], along[0]])
    return np.asarray(centre) + u.reshape(-1, 1) * along + v.reshape(-1, 1) * across, along, across


@pytest.mark.parametrize("angle", np.linspace(0, np.pi, 13))
def test_line_keypoints_lie_on_the_long_axis_evenly_between_its_percentiles(angle):
    pts, along, across = _rectangle_pixels(60, 12, angle)
    kp = axis_points(pts, 5, "line")
    rel = kp - [100.0, 80.0]
    assert np.allclose(rel @ across, 0, atol=1e-6)  # on the axis through the centre
    t = np.sort(rel @ along)
    assert np.allclose(t, np.linspace(-24, 24, 5), atol=0.3)  # 10th..90th percentile of a uniform 60


@pytest.mark.parametrize("angle", np.linspace(0, np.pi, 7))
def test_surface_keypoints_are_the_corners_of_the_inner_rectangle(angle):
    pts, along, across = _rectangle_pixels(60, 20, angle)
    kp = axis_points(pts, 4, "surface")
    rel = kp - [100.0, 80.0]
    a, c = np.abs(rel @ along), np.abs(rel @ across)
    assert np.allclose(a, 24, atol=0.3) and np.allclose(c, 8, atol=0.3)
    # in order around: consecutive corners differ in one coordinate only (no crossing edges)
    for i in range(4):
        d = rel[(i + 1) % 4] - rel[i]
        assert min(abs(d @ along), abs(d @ across)) < 1e-6


def test_the_plugin_on_true_masks_and_on_a_detectors(part_ds, tmp_path):
    coco = json.loads((part_ds / "annotations.json").read_bytes())
    cats = {c["id"]: c for c in coco["categories"]}
    preds = registry.run("axis", part_ds)
    assert len(preds) == len(coco["annotations"])
    by_ann = {(a["image_id"], a["category_id"], tuple(a["bbox"])): a for a in coco["annotations"]}
    for p in preds:
        a = by_ann[(p["image_id"], p["category_id"], tuple(p["bbox"]))]
        kp = np.asarray(p["keypoints"]).reshape(-1, 3)
        k = cats[p["category_id"]]["num_object_keypoints"]
        assert (kp[:k, 2] == 2).all() and (kp[k:] == 0).all()
        x, y, w, h = a["bbox"]  # on the object: near its mask's box (a surface's corners may leave it)
        m = 0.15 * np.hypot(w, h) if cats[p["category_id"]]["manifold"] == "surface" else 1e-6
        assert (kp[:k, 0] >= x - m).all() and (kp[:k, 0] <= x + w + m).all()
        assert (kp[:k, 1] >= y - m).all() and (kp[:k, 1] <= y + h + m).all()
    axis = score_records(preds, data=part_ds)["metrics"]
    rand = score_records(registry.run("random", part_ds), data=part_ds)["metrics"]
    assert rand["IoU_clip"] < axis["IoU_clip"] < 100.0  # above chance in the same boxes, below the truth

    # a detector's own masks and scores: here the truth's with one mask dropped and scores changed
    dets = [{"image_id": a["image_id"], "category_id": a["category_id"], "score": 0.5 + 0.01 * (j % 40),
             "bbox": a["bbox"], **({"segmentation": a["segmentation"]} if j else {})}
            for j, a in enumerate(coco["annotations"])]
    path = tmp_path / "dets.json"
    path.write_text(json.dumps(dets))
    mine = registry.run("axis", part_ds, {"masks": "predictions", "boxes": path})
    assert sorted(p["score"] for p in mine) == sorted(d["score"] for d in dets)
    first = next(p for p in mine if "segmentation" not in p)  # the one without a mask: its box's axis
    x, y, w, h = first["bbox"]
    kp = np.asarray(first["keypoints"]).reshape(-1, 3)
    k = cats[first["category_id"]]["num_object_keypoints"]
    want = axis_points(np.array([[x, y], [x + w, y], [x, y + h], [x + w, y + h]]), k,
                       cats[first["category_id"]]["manifold"])
    assert np.allclose(kp[:k, :2], want, atol=1e-3)
    with pytest.raises(GraspmeError, match="--masks predictions goes with --boxes"):
        registry.run("axis", part_ds, {"masks": "predictions"})
