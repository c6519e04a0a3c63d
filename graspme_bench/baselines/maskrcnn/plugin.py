"""The `maskrcnn` baseline plugin: its options, declared once, and how it runs and trains
(torch is imported only when it does)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from graspme_bench.baselines.maskrcnn.config import BACKBONES
from graspme_bench.baselines.options import Option
from graspme_bench.errors import MissingDependency, OptionError


def require_torch() -> None:
    try:
        import torch  # noqa: F401
        import torchvision  # noqa: F401
    except ImportError:
        raise MissingDependency("torch and torchvision (for the maskrcnn baseline)", "baseline") from None


class MaskRCNNBaseline:
    name = "maskrcnn"
    description = "Mask R-CNN with a keypoint head (the paper's GraspME), trained from scratch"
    options = (
        Option("checkpoint", Path, help="The trained model (RUN/model_final.pt).", required=True),
        Option("device", str, "cpu", "cpu or cuda."),
        Option("batch_size", int, 2, "Images per forward pass.", min=1, max=256),
        Option("max_detections", int, 100, "Detections kept per image (the mask and keypoint heads "
               "run on each).", min=1, max=100),
        Option("score_min", float, 0.05, "Drop detections scoring below this (torchvision's "
               "box_score_thresh).", min=0.0, max=1.0),
        Option("proposals", int, 1000, "RPN proposals kept after NMS per image (the box head runs "
               "on each).", min=1, max=10000),
        Option("norm_stats", str, "auto", "What the backbone's BatchNorm normalises with: `running` "
               "(the statistics gathered in training), `image` (each image's own, one image a "
               "forward pass), or `auto`: image for a model trained on fewer than 8 images a batch "
               "(whose running statistics mislead it), else running.",
               choices=("auto", "running", "image")),
    )
    train_options = (
        Option("config", str, help="A config of `baseline configs` (the paper's Table I).", required=True),
        Option("iterations", int, help="Override the config's (small runs).", min=1),
        Option("image_size", int, help="Override the config's.", min=32, max=4096),
        Option("batch_size", int, help="Override the config's.", min=1, max=512),
        Option("checkpoint_every", int, help="Override the config's.", min=1),
        Option("lr", float, help="Override the base learning rate (from-scratch short runs need more "
               "than 0.001).", min=1e-9, max=10.0),
        Option("warmup", int, help="Override: linear lr warm-up over the first N iterations "
               "(default 0).", min=0),
        Option("roi_samples", int, help="Override the ROI samples per image (128); a quarter are "
               "positives, and the mask and keypoint heads run on those: the bulk of a CPU iteration.",
               min=4, max=4096),
        Option("keypoint_head", str, help="Override the keypoint head's convs as COUNTxCHANNELS "
               "(the paper's 8x512; the CPU configs' 4x256)."),
        Option("keypoint_box_scale", float, help="Override: the keypoint head's window as a multiple "
               "of the box, about its centre (1: torchvision's; a keypoint outside the window can be "
               "neither learnt nor predicted, and a hidden end often lies outside the visible box: "
               "try 2).", min=1.0, max=4.0),
        Option("optimizer", str, help="Override the config's: sgd (momentum 0.9, the paper's) or adamw "
               "(from-scratch short runs; pair it with an lr near 0.0003).", choices=("sgd", "adamw")),
        Option("backbone", str, help="Override the config's backbone (with an FPN, from scratch): "
               "resnet50 / resnet101 (Table I's), or the lighter resnet18 / resnet34 for a CPU.",
               choices=BACKBONES),
        Option("init", Path, help="Start from the tensors of a local file whose names and shapes fit "
               "(torchvision's COCO keypointrcnn_resnet50_fpn state dict, or RUN/model_final.pt); "
               "the predictors for this split's classes and keypoints start fresh."),
        Option("keep_every", int, 0, "Also keep the weights every N iterations (RUN/model_N.pt), for a "
               "learning curve; 0: only the final ones.", min=0),
        Option("amp", bool, False, "Mixed precision (bfloat16 autocast; CUDA only)."),
        Option("loader_workers", int, 0, "Processes decoding the next batches ahead (no byte changes; "
               "0: in the training process).", min=0, max=64),
        Option("device", str, "cpu", "cpu or cuda."),
        Option("out", Path, help="Run folder (default: runs/<config>); a stopped run (Ctrl-C, SIGTERM: "
               "a checkpoint is saved first) resumes from its last checkpoint."),
    )

    def predict(self, subset_dir: Path, options: dict) -> list[dict]:
        require_torch()
        from graspme_bench.baselines.maskrcnn.predict import predict

        return predict(options["checkpoint"], Path(subset_dir), options["device"], options["batch_size"],
                       max_detections=options["max_detections"], score_min=options["score_min"],
                       proposals=options["proposals"], norm_stats=options["norm_stats"], progress=True)

    def image_predictor(self, subset_dir: Path, options: dict):
        """clutter's hook: one forward pass an image (batch_size does not apply)."""
        require_torch()
        from graspme_bench.baselines.maskrcnn.predict import image_predictor

        return image_predictor(options["checkpoint"], options["device"],
                               max_detections=options["max_detections"], score_min=options["score_min"],
                               proposals=options["proposals"], norm_stats=options["norm_stats"])

    def train(self, data: Path, options: dict, log: Callable[[str], None]) -> Path:
        from graspme_bench.baselines.maskrcnn.config import get_config

        cfg = get_config(options["config"]).with_overrides(
            iterations=options["iterations"], image_size=options["image_size"],
            batch_size=options["batch_size"], checkpoint_every=options["checkpoint_every"],
            lr=options["lr"], warmup_iterations=options["warmup"],
            box_batch_size_per_image=options["roi_samples"],
            keypoint_head=parse_head(options["keypoint_head"]), optimizer=options["optimizer"],
            keypoint_box_scale=options["keypoint_box_scale"], backbone=options["backbone"])
        require_torch()
        from graspme_bench.baselines.maskrcnn.train import train

        return train(cfg, data, options["out"] or Path("runs") / cfg.name, device=options["device"], log=log,
                     init=options["init"], amp=options["amp"], keep_every=options["keep_every"],
                     loader_workers=options["loader_workers"])


def parse_head(text: str | None) -> tuple[int, ...] | None:
    """'4x256' -> (256, 256, 256, 256)."""
    if text is None:
        return None
    try:
        count, channels = (int(x) for x in text.lower().split("x"))
    except ValueError:
        count = channels = 0
    if not (1 <= count <= 16 and channels >= 32 and channels % 32 == 0):
        raise OptionError(f"--keypoint-head {text!r}: COUNTxCHANNELS, 1-16 convs of a multiple of 32 "
                          f"channels (GroupNorm 32), e.g. 4x256")
    return (channels,) * count


plugin = MaskRCNNBaseline()
