"""Predictions of a trained Mask R-CNN on a subset, as a COCO results list `score` accepts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from pycocotools import mask as mask_utils

from graspme_bench.baselines.maskrcnn.config import MaskRCNNConfig, config_from_dict
from graspme_bench.baselines.maskrcnn.model import build_model
from graspme_bench.errors import GraspmeError
from graspme_bench.torch_data import GraspmeDataset


def load_model(checkpoint: Path, device: str = "cpu"):
    if not Path(checkpoint).is_file():
        raise GraspmeError(f"no checkpoint file {checkpoint} (`baseline train` writes RUN/model_final.pt)")
    try:
        ck = torch.load(checkpoint, map_location=device, weights_only=True)
    except Exception as e:  # noqa: BLE001  (torch raises UnpicklingError, RuntimeError, EOFError, ...)
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise GraspmeError(f"cannot read checkpoint {checkpoint}: not a file torch.save wrote "
                           f"({first[:120]})") from None
    if not isinstance(ck, dict) or not {"num_classes", "num_keypoints", "config", "model"} <= ck.keys():
        raise GraspmeError(f"{checkpoint} is not a model_final.pt of graspme-bench baseline train")
    cfg = config_from_dict(ck["config"])
    model = build_model(cfg, num_classes=ck["num_classes"], num_keypoints=ck["num_keypoints"])
    model.load_state_dict(ck["model"])
    return model.to(device).eval(), cfg, ck


# Trained on batches this small, BatchNorm's running statistics mislead the model at test time
# (docs/TRAINING.md: on 50 Part val scenes AP_bb 11.0 with them, 31.3 with each image's own)
IMAGE_STATS_BELOW_BATCH = 8
NORM_STATS = ("auto", "running", "image")


def norm_stats_for(cfg: MaskRCNNConfig, choice: str = "auto") -> str:
    """`running` or `image`: what the backbone's BatchNorm normalises with at test time."""
    if choice not in NORM_STATS:
        raise GraspmeError(f"norm_stats must be one of {', '.join(NORM_STATS)}, not {choice!r}")
    if choice != "auto":
        return choice
    return "image" if cfg.backbone_norm == "batch" and cfg.batch_size < IMAGE_STATS_BELOW_BATCH else "running"


def use_image_statistics(model: torch.nn.Module) -> int:
    """Make every BatchNorm normalise with the statistics of the batch it sees (one image at a
    time in predict) instead of its running ones, and leave those untouched; returns how many.
    torch's BatchNorm does so when it has no running buffers."""
    n = 0
    for m in model.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.running_mean = m.running_var = m.num_batches_tracked = None
            m.track_running_stats = False
            n += 1
    return n


@torch.no_grad()
def predict(checkpoint: Path, subset_dir: Path, device: str = "cpu", batch_size: int = 2, *,
            max_detections: int = 100, score_min: float = 0.05, proposals: int = 1000,
            progress: bool = False, loader_workers: int = 0, limit: int | None = None,
            norm_stats: str = "auto") -> list[dict]:
    """Top `max_detections` per image scoring at least `score_min`, from the best `proposals` RPN
    boxes. On a CPU the keypoint head's cost grows with the detections kept (8 convs of 512
    channels on each ROI, about 7 GFLOP), the box head's with the proposals. `norm_stats`
    (norm_stats_for): with `image` each image is its own forward pass, so that its predictions
    do not depend on the images batched with it."""
    from graspme_bench.progress import Progress

    model, cfg, ck, per_image = _ready(checkpoint, device, max_detections, score_min, proposals, norm_stats)
    ds = GraspmeDataset(subset_dir)
    if ds.num_keypoints != ck["num_keypoints"]:
        raise GraspmeError(f"the model predicts {ck['num_keypoints']} keypoints, {subset_dir} has K = "
                           f"{ds.num_keypoints}")
    first_cat = ds.categories[0]["id"]
    out = []
    images = ds if limit is None else torch.utils.data.Subset(ds, range(min(limit, len(ds))))  # a speed probe
    bar = Progress(len(images), "maskrcnn", unit="images", enabled=progress)
    # loader_workers: processes decoding the next images while the model runs (a GPU's case)
    batches = torch.utils.data.DataLoader(images, batch_size=batch_size, shuffle=False,
                                          num_workers=loader_workers, collate_fn=list,
                                          generator=torch.Generator().manual_seed(0))
    for items in batches:
        images_in = [x[0].to(device) for x in items]
        results = [model([x])[0] for x in images_in] if per_image else model(images_in)
        for (_, t), r in zip(items, results, strict=True):
            out += _records(r, t["image_id"], first_cat if cfg.class_agnostic else None)
        bar.update(len(items))
    return out


def _ready(checkpoint: Path, device: str, max_detections: int, score_min: float, proposals: int,
           norm_stats: str):
    """The model loaded and set for inference; (model, config, checkpoint, one image a pass?)."""
    model, cfg, ck = load_model(checkpoint, device)
    per_image = norm_stats_for(cfg, norm_stats) == "image" and use_image_statistics(model) > 0
    model.roi_heads.detections_per_img = max_detections
    model.roi_heads.score_thresh = score_min
    model.rpn._post_nms_top_n["testing"] = proposals  # torchvision keeps them in this dict
    model.rpn._pre_nms_top_n["testing"] = max(proposals, model.rpn._pre_nms_top_n["testing"])
    return model, cfg, ck, per_image


def _records(r: dict, image_id: int, agnostic_cat: int | None) -> list[dict]:
    """One image's detections as COCO results records (`agnostic_cat`: the category id a
    class-agnostic model's one class is given: any valid id, scored with --class-agnostic)."""
    out = []
    masks = (r["masks"][:, 0] > 0.5).cpu().numpy().astype(np.uint8)
    for j in range(len(r["scores"])):
        x1, y1, x2, y2 = (float(v) for v in r["boxes"][j])
        rle = mask_utils.encode(np.asfortranarray(masks[j]))
        kp = r["keypoints"][j].cpu().numpy()
        kp[:, 2] = 1.0
        out.append({"image_id": image_id, "score": round(float(r["scores"][j]), 5),
                    "category_id": int(r["labels"][j]) if agnostic_cat is None else agnostic_cat,
                    "bbox": [round(x1, 2), round(y1, 2), round(x2 - x1, 2), round(y2 - y1, 2)],
                    "segmentation": {"size": [int(v) for v in rle["size"]],
                                     "counts": rle["counts"].decode("ascii")},
                    "keypoints": [round(float(v), 2) for v in kp.reshape(-1)]})
    return out


def image_predictor(checkpoint: Path, device: str = "cpu", *, max_detections: int = 100,
                    score_min: float = 0.05, proposals: int = 1000, norm_stats: str = "auto"):
    """clutter's hook: the model loaded once, then one forward pass an image, the image given as
    `predict` reads it from its PNG (RGB / 255)."""
    model, cfg, ck, _ = _ready(checkpoint, device, max_detections, score_min, proposals, norm_stats)

    @torch.no_grad()
    def predict_one(obs) -> list[dict]:
        if len(obs.categories[0]["keypoints"]) != ck["num_keypoints"]:
            raise GraspmeError(f"the model predicts {ck['num_keypoints']} keypoints, the subset has K = "
                               f"{len(obs.categories[0]['keypoints'])}")
        x = torch.from_numpy(np.asarray(obs.rgb, dtype=np.float32) / 255.0).permute(2, 0, 1).contiguous()
        r = model([x.to(device)])[0]
        return _records(r, obs.image_id, obs.categories[0]["id"] if cfg.class_agnostic else None)
    return predict_one
