"""Mask R-CNN configs: frozen dataclasses read from configs.toml (no torch needed)."""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path

from graspme_bench.errors import GraspmeError

_FILE = Path(__file__).with_name("configs.toml")
AUGMENTATIONS = ("flip", "lighting", "saturation", "brightness", "contrast")
NORMS = ("batch", "group")
BACKBONES = ("resnet18", "resnet34", "resnet50", "resnet101")  # torchvision builds each without weights
OPTIMIZERS = ("sgd", "adamw")


@dataclass(frozen=True)
class MaskRCNNConfig:
    name: str
    backbone: str  # resnet50 | resnet101 (Table I's) | resnet18 | resnet34 (lighter, for a CPU), with an FPN
    split: str
    class_agnostic: bool
    iterations: int
    lr_steps: tuple[int, ...]
    lr: float
    momentum: float
    weight_decay: float
    batch_size: int
    rpn_batch_size_per_image: int
    box_batch_size_per_image: int
    image_size: int
    augmentations_per_batch: int
    augmentations: tuple[str, ...]
    checkpoint_every: int
    seed: int
    # Linear warm-up from lr/1000 over the first N iterations: 0 in the paper's schedules
    # (they fine-tune); from-scratch runs at a higher lr need it to stay stable.
    warmup_iterations: int = 0
    # Gradient-norm clipping (0: off): from-scratch training's early gradients are large.
    clip_grad_norm: float = 10.0
    # The backbone's normalization: "batch" (trainable BatchNorm, evaluated with its running
    # statistics) or "group" (GroupNorm, 32 groups: the same in training and evaluation, whatever
    # the batch size; He et al.'s from-scratch recipe).
    backbone_norm: str = "batch"
    # The keypoint head's 3 x 3 convs (their channels): torchvision's and the paper's 8 x 512.
    keypoint_head: tuple[int, ...] = (512,) * 8
    # "sgd" (with momentum: the paper's) or "adamw" (decoupled weight decay; per-parameter step
    # sizes, which from-scratch runs of a few hundred iterations fit far faster with).
    optimizer: str = "sgd"
    # The RPN's anchor sizes, one per FPN level (3 aspect ratios each): torchvision's, made for
    # objects of COCO at 800 px and of the paper's 512 px scenes. At 128 px most objects of a
    # scene are 12-60 px, smaller than the smallest of them: `scaled_anchors()` scales them
    # with the image size.
    anchor_sizes: tuple[int, ...] = (32, 64, 128, 256, 512)
    # The keypoint head's window as a multiple of the box (about its centre): 1, torchvision's
    # and the paper's. The box is the visible mask's, and a grasp keypoint at a hidden end lies
    # outside it (18.8 % of Simple's test objects, 8.7 % of Part's, most beyond the image's
    # edge): torchvision's keypoint loss drops such a keypoint and its heatmap covers the box
    # only, so the model can neither learn nor predict it. 2 leaves 5.6 % and 3.1 % out of reach.
    keypoint_box_scale: float = 1.0

    def lr_factor(self, it: int) -> float:
        """The lr multiplier after `it` scheduler steps: warm-up, then /10 at each of lr_steps."""
        f = 0.1 ** sum(it >= s for s in self.lr_steps)
        if it < self.warmup_iterations:
            a = it / self.warmup_iterations
            f *= 0.001 * (1 - a) + a
        return f

    def scaled_anchors(self) -> tuple[int, ...]:
        """torchvision's anchor sizes times image_size / 512 (at least 4 px): the same objects' sizes."""
        return tuple(max(4, round(a * self.image_size / 512)) for a in (32, 64, 128, 256, 512))

    def with_overrides(self, **kw) -> MaskRCNNConfig:
        """A copy with the non-None overrides (for small runs), the lr steps scaled with them."""
        kw = {k: v for k, v in kw.items() if v is not None}
        if "iterations" in kw and "lr_steps" not in kw:
            scale = kw["iterations"] / self.iterations
            kw["lr_steps"] = tuple(max(1, round(s * scale)) for s in self.lr_steps)
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def config_from_dict(d: dict) -> MaskRCNNConfig:
    """A config from its to_dict() (lists back to tuples); fields it predates keep their defaults."""
    return MaskRCNNConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def load_configs(path: Path = _FILE) -> dict[str, MaskRCNNConfig]:
    data = tomllib.loads(path.read_text())
    defaults = data.pop("defaults")
    out = {}
    for name, table in data.items():
        merged = {**defaults, **table}
        try:
            cfg = MaskRCNNConfig(name=name, **{k: tuple(v) if isinstance(v, list) else v
                                               for k, v in merged.items()})
        except TypeError as e:
            raise GraspmeError(f"{path}: [{name}]: {e}") from None
        if cfg.backbone not in BACKBONES or set(cfg.augmentations) - set(AUGMENTATIONS):
            raise GraspmeError(f"{path}: [{name}]: unknown backbone or augmentation")
        if len(cfg.anchor_sizes) != 5 or any(type(a) is not int or a < 1 for a in cfg.anchor_sizes):
            raise GraspmeError(f"{path}: [{name}]: anchor_sizes must be 5 positive integers (one a level)")
        if not 1.0 <= cfg.keypoint_box_scale <= 4.0:
            raise GraspmeError(f"{path}: [{name}]: keypoint_box_scale must be in [1, 4]")
        if cfg.optimizer not in OPTIMIZERS:
            raise GraspmeError(f"{path}: [{name}]: optimizer must be one of {', '.join(OPTIMIZERS)}")
        if cfg.backbone_norm not in NORMS or not cfg.keypoint_head:
            raise GraspmeError(f"{path}: [{name}]: backbone_norm must be one of {', '.join(NORMS)} and "
                               f"keypoint_head a non-empty list of channels")
        out[name] = cfg
    return out


def get_config(name: str) -> MaskRCNNConfig:
    configs = load_configs()
    if name not in configs:
        raise GraspmeError(f"unknown config {name!r}; known: {', '.join(configs)}")
    return configs[name]
