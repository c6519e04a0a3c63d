"""`baseline run ultralytics` on real Ultralytics models trained here for one epoch at 64 px on
the exports of the test split (skipped without ultralytics): what it writes is checked against
the models' own raw outputs, and it scores."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("ultralytics", reason="ultralytics is not installed (pip install -e '.[ultralytics]')")

TRAIN = """
import sys
from ultralytics import YOLO
model, data, project, name = sys.argv[1:]
YOLO(model).train(data=data, epochs=1, imgsz=64, batch=4, workers=0, device="cpu", plots=False,
                  val=False, project=project, name=name, exist_ok=True, amp=False, verbose=False)
"""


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
        yaml.write_text(yaml.read_text().replace("test: images/test", "train: images/test\nval: images/test"))
        r = subprocess.run([sys.executable, "-c", TRAIN, model, str(yaml), str(tmp / "runs"), task],
                           capture_output=True, text=True, timeout=600, env=_env(tmp))
        assert r.returncode == 0, r.stderr[-2000:]
        weights[task] = tmp / "runs" / task / "weights" / "last.pt"
    return tmp, weights


def test_the_plugin_writes_the_models_detections_as_benchmark_predictions(models, part_root, monkeypatch):
    from pycocotools import mask as mask_utils
    from ultralytics import YOLO

    from graspme_bench.baselines import registry
    from graspme_bench.score.api import score_records

    tmp, weights = models
    for k, v in _env(tmp).items():
        monkeypatch.setenv(k, v)
    subset = part_root / "test"
    coco = json.loads((subset / "annotations.json").read_bytes())
    cats = {c["name"]: c for c in coco["categories"]}
    opts = {"weights": weights["pose"], "seg_weights": weights["seg"], "image_size": 64, "score_min": 0.0,
            "max_detections": 5}
    preds = registry.run("ultralytics", subset, opts)
    # the raw outputs, read here from Ultralytics' Results without the plugin's code
    raw_pose, raw_seg = [], []
    for model, raw in ((YOLO(str(weights["pose"])), raw_pose), (YOLO(str(weights["seg"])), raw_seg)):
        for im in coco["images"]:
            r = model.predict(str(subset / im["file_name"]), imgsz=64, conf=0.0, max_det=5, device="cpu",
                              verbose=False)[0]
            for j in range(len(r.boxes)):
                raw.append((im["id"], model.names[int(r.boxes.cls[j])], float(r.boxes.conf[j]),
                            r.boxes.xyxy[j].numpy().astype(float),
                            r.keypoints.data[j].numpy() if r.keypoints is not None else None))
    poses = [p for p in preds if "keypoints" in p]  # in the model's order, image by image
    assert raw_pose and len(poses) == len(raw_pose)
    for p, (image_id, name, conf, (x1, y1, x2, y2), kp) in zip(poses, raw_pose, strict=True):
        assert p["image_id"] == image_id and abs(p["score"] - conf) < 1e-4
        assert np.allclose(p["bbox"], [x1, y1, x2 - x1, y2 - y1], atol=0.01)  # x, y, w, h
        cat = cats[name]
        assert p["category_id"] == cat["id"]  # by the model's class name
        got = np.asarray(p["keypoints"]).reshape(-1, 3)
        assert np.allclose(got[:, :2], kp[:, :2], atol=0.01)  # image pixels, not the 64 px input's
        k = cat["num_object_keypoints"]
        assert (got[:k, 2] == 2).all() and (got[k:, 2] == 0).all()
    # masks: at the image's size, inside the box of the segment detection they came from
    seg_boxes = {}
    for image_id, _, _, box, _ in raw_seg:
        seg_boxes.setdefault(image_id, []).append(box)
    masked = [p for p in preds if "segmentation" in p]
    assert masked
    for p in masked:
        m = mask_utils.decode(p["segmentation"])
        im = next(i for i in coco["images"] if i["id"] == p["image_id"])
        assert m.shape == (im["height"], im["width"])
        if m.any():
            ys, xs = np.nonzero(m)
            assert any(xs.min() >= b[0] - 1.5 and xs.max() <= b[2] + 0.5 and ys.min() >= b[1] - 1.5
                       and ys.max() <= b[3] + 0.5 for b in seg_boxes[p["image_id"]])
    report = score_records(preds, data=subset)
    assert report["dataset"]["images"] == len(coco["images"])


def test_the_plugin_refuses_a_model_of_the_wrong_task_in_one_line(models, part_root, tmp_path):
    tmp, weights = models
    argv = [sys.executable, "-m", "graspme_bench", "baseline", "run", "ultralytics", "--weights",
            str(weights["seg"]), "--data", str(part_root), "--subset", "test", "-o", str(tmp_path / "p.json")]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=300, env=_env(tmp))
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "is a segment model" in lines[0], r.stderr
    assert not (tmp_path / "p.json").exists()


def test_the_plugin_maps_chosen_detections_exactly(part_root, monkeypatch):
    """Detections chosen here (an untrained model's boxes all fill the image), handed over as
    Ultralytics' own Results: x1 y1 x2 y2 -> x y w h, class index -> the category of that name,
    keypoints in image pixels with v = 2 / 0, the segment model's mask at the image's size, merged
    into the pose detection whose box it overlaps."""
    import torch
    from pycocotools import mask as mask_utils
    from ultralytics.engine.results import Results

    from graspme_bench.baselines import registry, ultralytics_yolo

    subset = part_root / "test"
    coco = json.loads((subset / "annotations.json").read_bytes())
    im = coco["images"][0]
    h, w = im["height"], im["width"]
    names = {i: c["name"] for i, c in enumerate(coco["categories"])}
    cat = coco["categories"][2]  # not the first: an index mix-up shows
    kp = torch.zeros(1, 10, 3)
    kp[0, :, 0], kp[0, :, 1], kp[0, :, 2] = torch.arange(10) + 30.5, torch.arange(10) + 40.25, 0.7
    mask = torch.zeros(1, h, w)
    mask[0, 44:80, 21:61] = 1  # rows 44..79, columns 21..60

    class Known:
        def __init__(self, task):
            self.task, self.names = task, names

        def predict(self, sources, **kw):
            out = []
            for s in sources:
                first = s.endswith(im["file_name"])
                box = torch.tensor([[20.5, 43.25, 61.0, 80.5, 0.875, 2.0]]) if first else torch.zeros(0, 6)
                extra = ({"keypoints": kp if first else torch.zeros(0, 10, 3)} if self.task == "pose"
                         else {"masks": mask if first else torch.zeros(0, h, w)})
                out.append(Results(np.zeros((h, w, 3), np.uint8), path=s, names=names, boxes=box, **extra))
            return out

    monkeypatch.setattr(ultralytics_yolo, "_yolo", lambda path, task: Known(task))
    preds = registry.run("ultralytics", subset, {"weights": subset, "seg_weights": subset})
    assert len(preds) == 1
    p = preds[0]
    assert p["image_id"] == im["id"] and p["category_id"] == cat["id"] and p["score"] == 0.875
    assert p["bbox"] == [20.5, 43.25, 40.5, 37.25]
    got = np.asarray(p["keypoints"]).reshape(-1, 3)
    assert np.allclose(got[:, 0], np.arange(10) + 30.5) and np.allclose(got[:, 1], np.arange(10) + 40.25)
    k = cat["num_object_keypoints"]
    assert (got[:k, 2] == 2).all() and (got[k:, 2] == 0).all()
    m = mask_utils.decode(p["segmentation"])
    want = np.zeros((h, w), np.uint8)
    want[44:80, 21:61] = 1
    assert m.shape == (h, w) and (m & want).sum() / (m | want).sum() > 0.9
