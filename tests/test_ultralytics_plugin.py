"""`baseline run ultralytics` on real Ultralytics models trained here for one epoch at 64 px on
the exports of the test split (skipped without ultralytics): its detections are checked, one by
one, against what Ultralytics' own `yolo pose val` / `yolo segment val` write with save_json
(the same weights, images, conf, NMS and max_det), and it scores."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ultralytics", reason="ultralytics is not installed (pip install -e '.[ultralytics]')")

TRAIN = """
import sys
from pathlib import Path
from ultralytics import YOLO
model, data, project, name = sys.argv[1:]
YOLO(model).train(data=data, epochs=1, imgsz=64, batch=4, workers=0, device="cpu", plots=False,
                  val=False, project=project, name=name, exist_ok=True, amp=False, verbose=False)
"""

YOLO_CLI = "import sys; from ultralytics.cfg import entrypoint; sys.exit(entrypoint())"


def _env(tmp):
    # offline, its settings in the test's folder, one thread: as CI runs it
    return {**os.environ, "YOLO_OFFLINE": "1", "YOLO_CONFIG_DIR": str(tmp / "cfg"), "OMP_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def models(tmp_path_factory, part_root):
    from click.testing import CliRunner

    from graspme_bench.cli import cli

    tmp = tmp_path_factory.mktemp("ultralytics")
    weights = {}
    for task, model in (("pose", "yolo11n-pose.yaml"), ("seg", "yolo11n-seg.yaml")):
        out = tmp / f"yolo-{task}"
        r = CliRunner().invoke(cli, ["export", f"yolo-{task}", str(part_root), str(out)])
        assert r.exit_code == 0, r.output
        yaml = out / "data.yaml"  # the fixture has a test subset only: train and validate on it
        yaml.write_text(yaml.read_text() + "train: images/test\nval: images/test\n")
        r = subprocess.run([sys.executable, "-c", TRAIN, model, str(yaml), str(tmp / "runs"), task],
                           capture_output=True, text=True, timeout=600, env=_env(tmp))
        assert r.returncode == 0, r.stderr[-2000:]
        weights[task] = tmp / "runs" / task / "weights" / "last.pt"
    return tmp, weights


def _ultralytics_val(tmp, task, weights, yaml, name, extra=()):
    """Ultralytics' own CLI (what the `yolo` command runs), in its own process: the predictions.json
    it writes."""
    argv = [sys.executable, "-c", YOLO_CLI, task, "val", f"model={weights}", f"data={yaml}", "split=test",
            "imgsz=64", "save_json=True", "plots=False", "device=cpu", f"project={tmp / 'val'}",
            f"name={name}", "exist_ok=True", *extra]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=600, env=_env(tmp))
    assert r.returncode == 0, r.stderr[-2000:] + r.stdout[-2000:]
    return json.loads((tmp / "val" / name / "predictions.json").read_bytes())


def test_the_plugins_detections_are_ultralytics_vals_one_by_one(models, part_root, monkeypatch):
    """Issue 46: on the same weights and images the plugin (then on `predict`) gave 90 detections
    where `yolo pose val` gave 1,170 at conf 0.001. Here every detection val writes is one of the
    plugin's, with its image, class (by name), score, box, keypoints and mask, and no other."""
    from graspme_bench.baselines import registry
    from graspme_bench.score.api import score_records

    tmp, weights = models
    for k, v in _env(tmp).items():
        monkeypatch.setenv(k, v)
    subset = part_root / "test"
    coco = json.loads((subset / "annotations.json").read_bytes())
    cats = {c["name"]: c for c in coco["categories"]}
    by_id = {c["id"]: c for c in coco["categories"]}
    names = [c["name"] for c in coco["categories"]]  # the export's class order
    preds = registry.run("ultralytics", subset, {"weights": weights["pose"], "seg_weights": weights["seg"],
                                                 "image_size": 64, "max_detections": 300})
    # Ultralytics' defaults (conf 0.001, iou 0.7), max_det 300 as its val, on the test's own exports
    pose = _ultralytics_val(tmp, "pose", weights["pose"], tmp / "yolo-pose" / "data.yaml", "pose")
    seg = _ultralytics_val(tmp, "segment", weights["seg"], tmp / "yolo-seg" / "data.yaml", "seg")
    poses = [p for p in preds if "keypoints" in p]
    assert len(pose) > len(coco["images"]) and len(poses) == len(pose)  # val keeps several a box
    key = lambda p: (p["image_id"], -p["score"], p["category_id"], tuple(p["bbox"]))  # noqa: E731
    cat_of = lambda r: cats[names[r["category_id"] - 1]]["id"]  # noqa: E731 - index + 1, as val writes
    want = sorted(({"image_id": r["image_id"], "category_id": cat_of(r), "score": r["score"],
                    "bbox": r["bbox"], "keypoints": r["keypoints"]} for r in pose), key=key)
    for p, w in zip(sorted(poses, key=key), want, strict=True):
        assert (p["image_id"], p["category_id"]) == (w["image_id"], w["category_id"])
        assert p["score"] == w["score"] and np.allclose(p["bbox"], w["bbox"], atol=1e-3)
        got, kp = np.asarray(p["keypoints"]).reshape(-1, 3), np.asarray(w["keypoints"]).reshape(-1, 3)
        assert np.allclose(got[:, :2], kp[:, :2], atol=1e-3)  # image pixels, as val writes them
        k = by_id[p["category_id"]]["num_object_keypoints"]
        assert (got[:k, 2] == 2).all() and (got[k:, 2] == 0).all()
    # every mask is one val wrote for that image and class (merged, or left as its own detection)
    masks = {(r["image_id"], cat_of(r), r["segmentation"]["counts"]) for r in seg}
    masked = [p for p in preds if "segmentation" in p]
    assert masked and len([p for p in preds if "keypoints" not in p]) <= len(seg)
    for p in masked:
        assert (p["image_id"], p["category_id"], p["segmentation"]["counts"]) in masks
    report = score_records(preds, data=subset)
    assert report["dataset"]["images"] == len(coco["images"])


def test_the_plugin_hands_its_options_to_ultralytics_val(part_root, monkeypatch):
    """conf, iou, max_det, imgsz, batch, device and the subset as val's own arguments; val's
    records mapped as `convert ultralytics` maps them (class index + 1 -> the category of that
    name, v = 2 / 0, the segment model's mask merged into the pose detection it overlaps)."""
    from graspme_bench.baselines import registry, ultralytics_yolo

    subset = part_root / "test"
    coco = json.loads((subset / "annotations.json").read_bytes())
    im = coco["images"][0]
    h, w = im["height"], im["width"]
    names = {i: c["name"] for i, c in enumerate(coco["categories"])}
    cat = coco["categories"][2]  # not the first: an index mix-up shows
    mask = np.zeros((h, w), np.uint8, order="F")
    mask[44:80, 21:61] = 1
    from pycocotools import mask as mask_utils

    rle = mask_utils.encode(mask)
    rle = {"size": [h, w], "counts": rle["counts"].decode()}
    box = [20.5, 43.25, 40.5, 37.25]
    kps = [v for i in range(10) for v in (30.5 + i, 40.25 + i, 0.7)]
    calls = []

    class Known:
        def __init__(self, task):
            self.task, self.names = task, names

        def val(self, **kw):
            calls.append((self.task, kw))
            assert Path(kw["data"]).is_file() and "train:" in Path(kw["data"]).read_text()
            out = Path(kw["project"]) / kw["name"]
            out.mkdir(parents=True, exist_ok=True)
            rec = {"image_id": im["id"], "file_name": f"{im['id']:07d}.png", "category_id": 3,
                   "bbox": box, "score": 0.875}
            rec.update({"keypoints": kps} if self.task == "pose" else {"segmentation": rle})
            (out / "predictions.json").write_text(json.dumps([rec]))

    monkeypatch.setattr(ultralytics_yolo, "_yolo", lambda path, task: Known(task))
    preds = registry.run("ultralytics", subset, {"weights": subset, "seg_weights": subset, "score_min": 0.25,
                                                 "nms_iou": 0.6, "max_detections": 50, "image_size": 96,
                                                 "batch_size": 3})
    assert [t for t, _ in calls] == ["pose", "segment"]
    for _, kw in calls:
        assert (kw["conf"], kw["iou"], kw["max_det"], kw["imgsz"], kw["batch"], kw["split"]) == \
            (0.25, 0.6, 50, 96, 3, "test")
        assert kw["save_json"] is True and kw["device"] == "cpu"
    assert len(preds) == 1
    p = preds[0]
    assert p["image_id"] == im["id"] and p["category_id"] == cat["id"] and p["score"] == 0.875
    assert p["bbox"] == box
    got = np.asarray(p["keypoints"]).reshape(-1, 3)
    assert np.allclose(got[:, 0], np.arange(10) + 30.5) and np.allclose(got[:, 1], np.arange(10) + 40.25)
    k = cat["num_object_keypoints"]
    assert (got[:k, 2] == 2).all() and (got[k:, 2] == 0).all()
    assert (mask_utils.decode(p["segmentation"]) == mask).all()


def test_the_plugin_refuses_a_model_of_the_wrong_task_in_one_line(models, part_root, tmp_path):
    tmp, weights = models
    argv = [sys.executable, "-m", "graspme_bench", "baseline", "run", "ultralytics", "--weights",
            str(weights["seg"]), "--data", str(part_root), "--subset", "test", "-o", str(tmp_path / "p.json")]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=300, env=_env(tmp))
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "is a segment model" in lines[0], r.stderr
    assert not (tmp_path / "p.json").exists()


def test_the_per_image_hook_gives_vals_detections_of_that_image_and_clears_a_scene(models, part_root,
                                                                                 monkeypatch):
    """clutter's hook, shown one image in memory, gives the detections the val-based plugin gives
    that image in the whole subset, every one; and the loop runs on it."""
    from graspme_bench.baselines import registry
    from graspme_bench.baselines.observation import Observation
    from graspme_bench.dataset.layout import read_annotations, read_image
    from graspme_bench.grasp.clutter import clutter

    tmp, weights = models
    for k, v in _env(tmp).items():
        monkeypatch.setenv(k, v)
    subset = part_root / "test"
    opts = {"weights": weights["pose"], "seg_weights": weights["seg"], "image_size": 64}
    coco = read_annotations(subset)
    preds = registry.run("ultralytics", subset, opts)
    hook = registry.image_predictor("ultralytics", subset, opts)
    key = lambda p: (-p["score"], p["category_id"], tuple(p["bbox"]))  # noqa: E731
    for im in coco["images"][:3]:
        rgb = np.asarray(read_image(subset, im["file_name"]).convert("RGB"))
        mine = hook(Observation(0, 0, im, rgb, np.zeros(rgb.shape[:2]), (), tuple(coco["categories"])))
        theirs = [p for p in preds if p["image_id"] == im["id"]]
        assert theirs and sorted(mine, key=key) == sorted(theirs, key=key)
    report = clutter("ultralytics", subset, scenes=1, options=opts)
    assert report["scenes"][0]["attempts"] or report["scenes"][0]["stop"] == "nothing predicted"
