"""`ultralytics`: a user's own Ultralytics YOLO pose model (and optionally a segment model) run on
a subset's images, written as benchmark predictions (pip install 'graspme-bench[ultralytics]';
imported only when used).

The detections are Ultralytics' own: the plugin exports the subset (`export yolo-pose` /
`yolo-seg`, into a temporary folder) and runs the model's validator on it with `save_json`, as
`yolo pose val ... save_json=True` does, then converts that predictions.json with the converter of
`graspme-bench convert ultralytics` (categories by the model's class names, v = 2 for each type's
own keypoints and 0 for its padding, the segment model's masks merged into the pose detections by
box IoU). So the plugin and `yolo pose val` + `convert ultralytics` give the same predictions.
Not `predict`: its NMS keeps one class a box where val keeps every class above `conf`
(multi-label), and it resizes with another interpolation than val's loader, so on the same
weights and images it gave other (and far fewer) detections than val (issue 46).

clutter's per-image hook does the same one image at a time: the image is written as a one-image
folder (a PNG, an empty label file, a data.yaml with the model's names) and the validator run on
it, so that its detections are those val gives that image in the whole subset (tested). Not
`predict` here either: besides the NMS, val letterboxes a 128 px image onto a 160 px canvas (its
rect batches pad by half a stride) where predict does not pad it, and the model sees another
input."""

from __future__ import annotations

import json
import logging
import shutil
import tempfile
import weakref
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from graspme_bench.baselines.options import Option
from graspme_bench.errors import GraspmeError, MissingDependency


def _yolo(path: Path, task: str):
    try:
        from ultralytics import YOLO
    except ImportError:
        raise MissingDependency("ultralytics (for the ultralytics baseline)", "ultralytics") from None
    if not Path(path).is_file():
        raise GraspmeError(f"{path}: no such weights file")
    if Path(path).suffix.lower() != ".pt":  # Ultralytics reads any other name as a model to build
        raise GraspmeError(f"{path} is not Ultralytics weights: give the .pt file `yolo ... train` saved "
                           f"(runs/.../weights/best.pt)")
    try:
        model = YOLO(str(path))
    except Exception as e:  # noqa: BLE001 - not a model file: one line, not Ultralytics' traceback
        raise GraspmeError(f"cannot load {path} as an Ultralytics model ({type(e).__name__})") from None
    if model.task != task:
        raise GraspmeError(f"{path} is a {model.task} model; this option takes a {task} model")
    return model


@contextmanager
def _quiet_ultralytics(keep: int = logging.WARNING):
    """Ultralytics' validator logs its metric tables to stdout: kept to warnings here (to errors
    for a one-image folder, whose missing labels it warns of at every image)."""
    from ultralytics.utils import LOGGER

    level = LOGGER.level
    LOGGER.setLevel(keep)
    try:
        yield
    finally:
        LOGGER.setLevel(level)


def run_val(model, subset_dir: Path, options: dict, work: Path) -> list[dict]:
    """Ultralytics' save_json records of `model` on the subset's images: its validator run on the
    subset's export in `work`, with the options as `yolo ... val` arguments."""
    from graspme_bench.export.yolo import export_yolo_pose, export_yolo_seg

    subset = Path(subset_dir).name
    if subset not in ("train", "val", "test"):
        raise GraspmeError(f"{subset_dir}: the ultralytics plugin runs on a train, val or test subset")
    task = model.task
    data = work / f"data-{task}"
    if task == "pose":
        yaml = export_yolo_pose(subset_dir, data, summary=False)
    else:
        yaml = export_yolo_seg(subset_dir, data)
    # Ultralytics refuses a data.yaml without train and val: both name the subset, which is read alone
    text = yaml.read_text()
    missing = [k for k in ("train", "val") if f"\n{k}:" not in text]
    yaml.write_text(text + "".join(f"{k}: images/{subset}\n" for k in missing))
    return _val(model, yaml, subset, options, work)


def val_one_image(model, rgb: np.ndarray, image_id: int, num_keypoints: int, options: dict,
                  work: Path) -> list[dict]:
    """Ultralytics' save_json records of `model` on one image held in memory: written as a
    one-image folder in `work` (named by the image id, as the exports name images) and run
    through the validator as run_val runs it on a subset."""
    from PIL import Image

    task = model.task
    root = work / f"one-{task}"
    shutil.rmtree(root, ignore_errors=True)  # the last image, and Ultralytics' label cache
    (root / "images" / "test").mkdir(parents=True)
    (root / "labels" / "test").mkdir(parents=True)
    Image.fromarray(np.asarray(rgb, dtype=np.uint8)).save(root / "images" / "test" / f"{image_id}.png")
    (root / "labels" / "test" / f"{image_id}.txt").write_text("")
    lines = [f"path: {root}", "train: images/test", "val: images/test", "test: images/test", "names:"]
    lines += [f"  {i}: {model.names[i]}" for i in range(len(model.names))]
    if task == "pose":
        lines += [f"kpt_shape: [{num_keypoints}, 3]", f"flip_idx: {list(range(num_keypoints))}"]
    (root / "data.yaml").write_text("\n".join(lines) + "\n")
    return _val(model, root / "data.yaml", "test", {**options, "batch_size": 1}, work, logging.ERROR)


def _val(model, yaml: Path, split: str, options: dict, work: Path, keep: int = logging.WARNING) -> list[dict]:
    task = model.task
    with _quiet_ultralytics(keep):
        model.val(data=str(yaml), split=split, imgsz=options["image_size"], conf=options["score_min"],
                  iou=options["nms_iou"], max_det=options["max_detections"], batch=options["batch_size"],
                  device=options["device"], save_json=True, plots=False, project=str(work), name=task,
                  exist_ok=True, verbose=False)
    path = work / task / "predictions.json"
    out = json.loads(path.read_bytes()) if path.exists() else []  # none written: no detections
    path.unlink(missing_ok=True)
    return out


class UltralyticsBaseline:
    name = "ultralytics"
    description = "your Ultralytics YOLO pose model (+ a segment model's masks), run on the subset"
    options = (
        Option("weights", Path, help="The pose model (e.g. runs/pose/train/weights/best.pt), trained "
               "on `export yolo-pose` of this split.", required=True),
        Option("seg_weights", Path, help="A segment model (`export yolo-seg`): its masks are merged "
               "into the pose detections by box IoU."),
        Option("image_size", int, 512, "Inference size (Ultralytics' imgsz): the size it was trained at.",
               min=32, max=4096),
        Option("score_min", float, 0.001, "Drop detections below this confidence (Ultralytics' val "
               "conf; its default 0.001).", min=0.0, max=1.0),
        Option("nms_iou", float, 0.7, "NMS IoU (Ultralytics' val iou; its default 0.7).", min=0.0, max=1.0),
        Option("max_detections", int, 100, "Detections kept per image (Ultralytics' val max_det: its "
               "default 300, but the scorer keeps the 100 best of each image).", min=1, max=300),
        Option("batch_size", int, 16, "Images per batch (Ultralytics' val batch).", min=1, max=512),
        Option("device", str, "cpu", "cpu, cuda, or a CUDA index (Ultralytics' device)."),
    )

    def predict(self, subset_dir: Path, options: dict) -> list[dict]:
        from graspme_bench.convert.from_ultralytics import convert
        from graspme_bench.dataset.layout import read_annotations

        coco = read_annotations(subset_dir)
        pose = _yolo(options["weights"], "pose")
        names = [pose.names[i] for i in range(len(pose.names))]
        seg = None
        if options["seg_weights"] is not None:
            seg = _yolo(options["seg_weights"], "segment")
            if [seg.names[i] for i in range(len(seg.names))] != names:
                raise GraspmeError(f"{options['seg_weights']} has other classes than {options['weights']}")
        with tempfile.TemporaryDirectory(prefix="graspme-ultralytics-") as tmp:
            poses = run_val(pose, Path(subset_dir), options, Path(tmp))
            segs = run_val(seg, Path(subset_dir), options, Path(tmp)) if seg is not None else None
        ids = {im["id"] for im in coco["images"]}
        preds, _ = convert(poses, names, coco["categories"], ids, segs, index_base="1")
        return preds

    def image_predictor(self, subset_dir: Path, options: dict):
        """clutter's hook: the models loaded once; each image through the validator as a one-image
        folder (val_one_image), converted as `predict` converts."""
        from graspme_bench.convert.from_ultralytics import convert

        pose = _yolo(options["weights"], "pose")
        names = [pose.names[i] for i in range(len(pose.names))]
        seg = None if options["seg_weights"] is None else _yolo(options["seg_weights"], "segment")
        if seg is not None and [seg.names[i] for i in range(len(seg.names))] != names:
            raise GraspmeError(f"{options['seg_weights']} has other classes than {options['weights']}")
        work = Path(tempfile.mkdtemp(prefix="graspme-ultralytics-"))
        weakref.finalize(self, shutil.rmtree, work, True)  # removed when the process ends

        def predict_one(obs) -> list[dict]:
            K = len(obs.categories[0]["keypoints"])
            poses = val_one_image(pose, obs.rgb, obs.image_id, K, options, work)
            segs = None if seg is None else val_one_image(seg, obs.rgb, obs.image_id, K, options, work)
            preds, _ = convert(poses, names, list(obs.categories), {obs.image_id}, segs, index_base="1")
            return preds
        return predict_one


plugin = UltralyticsBaseline()
