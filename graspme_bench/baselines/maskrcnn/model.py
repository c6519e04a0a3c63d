"""torchvision's Mask R-CNN with a keypoint branch in the same ROI heads: one model predicts
class, box, mask and K keypoints. Built from scratch (no weights can be downloaded), which
needs normalization the fine-tuning recipe does without:
- the backbone's norm layers are trainable BatchNorm (the frozen ones torchvision uses for
  fine-tuning would keep their random statistics), all layers trainable;
- the mask head's 4 convs and the keypoint head's 8 convs each get a GroupNorm (32 groups, as
  in He et al., "Rethinking ImageNet Pre-training", which trains Mask R-CNN from scratch):
  without it their randomly initialised stacks start with mask logits in the tens and the
  loss diverges within a few dozen iterations. GroupNorm does not depend on how many ROIs a
  batch has. The training loop also clips the gradient norm (`clip_grad_norm`)."""

from __future__ import annotations

import torch
from torch import nn
from torchvision.models.detection import MaskRCNN
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.backbone_utils import resnet_fpn_backbone
from torchvision.models.detection.keypoint_rcnn import KeypointRCNNPredictor
from torchvision.models.detection.mask_rcnn import MaskRCNNHeads
from torchvision.ops import MultiScaleRoIAlign

from graspme_bench.baselines.maskrcnn.config import MaskRCNNConfig


def _group_norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(32, channels)


class KeypointHeadGN(nn.Sequential):
    """torchvision's KeypointRCNNHeads (3 x 3 convs + ReLU) with a GroupNorm after each conv."""

    def __init__(self, in_channels: int, layers: tuple[int, ...]):
        mods: list[nn.Module] = []
        for out in layers:
            conv = nn.Conv2d(in_channels, out, 3, stride=1, padding=1, bias=False)
            nn.init.kaiming_normal_(conv.weight, mode="fan_out", nonlinearity="relu")
            mods += [conv, _group_norm(out), nn.ReLU(inplace=True)]
            in_channels = out
        super().__init__(*mods)


class ScaledRoIAlign(nn.Module):
    """The keypoint branch's RoIAlign over each box scaled by `scale` about its centre (not
    clipped to the image: a hidden end may lie beyond its edge). torchvision's RoIHeads hands the
    keypoint pool, the keypoint loss and the keypoint inference one list of boxes; the scaled
    boxes replace that list's items, so that all three work in the same, larger window."""

    def __init__(self, pool: nn.Module, scale: float):
        super().__init__()
        self.pool, self.scale = pool, scale

    def forward(self, features, proposals: list[torch.Tensor], image_shapes):
        for i, b in enumerate(proposals):
            centre, half = (b[:, :2] + b[:, 2:]) / 2, (b[:, 2:] - b[:, :2]) * (self.scale / 2)
            proposals[i] = torch.cat([centre - half, centre + half], dim=1)
        return self.pool(features, proposals, image_shapes)


def build_model(cfg: MaskRCNNConfig, *, num_classes: int, num_keypoints: int) -> MaskRCNN:
    """Mask R-CNN + keypoint head. num_classes counts the background (2 when class-agnostic)."""
    norm = torch.nn.BatchNorm2d if cfg.backbone_norm == "batch" else _group_norm
    backbone = resnet_fpn_backbone(backbone_name=cfg.backbone, weights=None, norm_layer=norm,
                                   trainable_layers=5)
    mask_head = MaskRCNNHeads(backbone.out_channels, [256, 256, 256, 256], 1, norm_layer=_group_norm)
    model = MaskRCNN(backbone, num_classes=num_classes, min_size=cfg.image_size, max_size=cfg.image_size,
                     rpn_batch_size_per_image=cfg.rpn_batch_size_per_image,
                     box_batch_size_per_image=cfg.box_batch_size_per_image, box_detections_per_img=100,
                     mask_head=mask_head,
                     rpn_anchor_generator=AnchorGenerator(tuple((a,) for a in cfg.anchor_sizes),
                                                          ((0.5, 1.0, 2.0),) * len(cfg.anchor_sizes)))
    keypoint_pool = MultiScaleRoIAlign(["0", "1", "2", "3"], output_size=14, sampling_ratio=2)
    model.roi_heads.keypoint_roi_pool = (keypoint_pool if cfg.keypoint_box_scale == 1.0
                                         else ScaledRoIAlign(keypoint_pool, cfg.keypoint_box_scale))
    model.roi_heads.keypoint_head = KeypointHeadGN(backbone.out_channels, tuple(cfg.keypoint_head))
    model.roi_heads.keypoint_predictor = KeypointRCNNPredictor(cfg.keypoint_head[-1], num_keypoints)
    return model
