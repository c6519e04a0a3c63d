"""`ultralytics`: a user's own Ultralytics YOLO pose model (and optionally a segment model) run on
a subset's images, written as benchmark predictions (pip install 'graspme-bench[ultralytics]';
imported only when used).

The model's outputs become the records Ultralytics' own `save_json` writes (image id, class index
+ 1, bbox x y w h, score, keypoints x y conf, an RLE mask at the image's size) and go through the
converter of `graspme-bench convert ultralytics`: categories by the model's class names, v = 2 for
each type's own keypoints and 0 for its padding, the segment model's masks merged into the pose
detections by box IoU. So the plugin and the converter give the same predictions for the same
detections."""

from __future__ import annotations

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


def _polygons_rle(polys, h: int, w: int) -> dict:
    """The union of a detection's outline polygons (image pixels) as a COCO RLE of h x w."""
    from pycocotools import mask as mask_utils

    flat = [p.reshape(-1).astype(np.float64).tolist() for p in polys if len(p) >= 3]
    if not flat:
        rle = mask_utils.encode(np.zeros((h, w), dtype=np.uint8, order="F"))
    else:
        rle = mask_utils.merge(mask_utils.frPyObjects(flat, h, w))
    return {"size": [int(v) for v in rle["size"]], "counts": rle["counts"].decode("ascii")}


def run_model(model, images: list[tuple[int, Path]], options: dict, field: str) -> list[dict]:
    """The model's detections on `images` [(image id, file)] as Ultralytics save_json records."""
    from graspme_bench.progress import Progress

    out = []
    bar = Progress(len(images), f"ultralytics {model.task}", unit="images",
                   enabled=options.get("progress", False))
    for s in range(0, len(images), options["batch_size"]):
        chunk = images[s:s + options["batch_size"]]
        results = model.predict([str(f) for _, f in chunk], imgsz=options["image_size"],
                                conf=options["score_min"], max_det=options["max_detections"],
                                device=options["device"], verbose=False)
        for (image_id, _), r in zip(chunk, results, strict=True):
            h, w = r.orig_shape
            xyxy = r.boxes.xyxy.cpu().numpy().astype(np.float64)
            conf = r.boxes.conf.cpu().numpy().astype(np.float64)
            cls = r.boxes.cls.cpu().numpy().astype(int)
            kps = r.keypoints.data.cpu().numpy().astype(np.float64) if field == "keypoints" else None
            for j in range(len(conf)):
                x1, y1, x2, y2 = xyxy[j].tolist()
                rec = {"image_id": image_id, "category_id": int(cls[j]) + 1,  # as save_json: index + 1
                       "score": round(float(conf[j]), 5),
                       "bbox": [round(x1, 2), round(y1, 2), round(x2 - x1, 2), round(y2 - y1, 2)]}
                if field == "keypoints":
                    rec["keypoints"] = [round(float(v), 2) for v in kps[j].reshape(-1)]
                else:
                    rec["segmentation"] = _polygons_rle([r.masks.xy[j]], h, w)
                out.append(rec)
        bar.update(len(chunk))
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
        Option("score_min", float, 0.001, "Drop detections below this confidence (Ultralytics' val uses "
               "0.001).", min=0.0, max=1.0),
        Option("max_detections", int, 100, "Detections kept per image.", min=1, max=100),
        Option("batch_size", int, 16, "Images per call.", min=1, max=512),
        Option("device", str, "cpu", "cpu, cuda, or a CUDA index (Ultralytics' device)."),
    )

    def predict(self, subset_dir: Path, options: dict) -> list[dict]:
        from graspme_bench.convert.from_ultralytics import convert
        from graspme_bench.dataset.layout import read_annotations

        coco = read_annotations(subset_dir)
        images = [(im["id"], Path(subset_dir) / im["file_name"]) for im in coco["images"]]
        pose = _yolo(options["weights"], "pose")
        names = [pose.names[i] for i in range(len(pose.names))]
        opts = {**options, "progress": True}
        poses = run_model(pose, images, opts, "keypoints")
        segs = None
        if options["seg_weights"] is not None:
            seg = _yolo(options["seg_weights"], "segment")
            if [seg.names[i] for i in range(len(seg.names))] != names:
                raise GraspmeError(f"{options['seg_weights']} has other classes than {options['weights']}")
            segs = run_model(seg, images, opts, "segmentation")
        preds, _ = convert(poses, names, coco["categories"], {i for i, _ in images}, segs, index_base="1")
        return preds


plugin = UltralyticsBaseline()
