"""torchvision's Mask R-CNN with a keypoint branch in the same ROI heads: one model predicts
class, box, mask and K keypoints. Built from scratch (no weights can be downloaded), which
needs normalization the fine-tuning recipe does without:
- the backbone's norm layers are trainable BatchNorm (the frozen ones torchvision uses for
  fine-tuning would keep their random statistics), all layers trainable;
- the mask head's 4 convs and the keypoint head's 8 convs each get a GroupNorm (32 groups, as
  in He et al., "Rethinking ImageNet Pre-training", which trains Mask R-CNN from scratch):
  without it their randomly initialised stacks start with mask logits in the tens and the
  loss diverges within a few dozen iterations. GroupNorm does not depend on how many ROIs a
  batch has. The training loop also clips the gradient norm (`clip_grad_norm`);
- masks are encoded and pasted with a box's continuous edges (pixel i spans [i, i + 1]), as
  detectron2 does: torchvision samples the mask targets half a pixel off (RoIAlign with
  aligned=False) and pastes a box one pixel wider and at whole pixels, which caps the mask AP
  of perfect 28 x 28 masks in perfect boxes at 75.5 on 8 Part scenes at 128 px (89.9 with the
  targets aligned only; 100 with both; docs/TRAINING.md)."""

from __future__ import annotations

import contextlib
import math

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.models.detection import MaskRCNN
from torchvision.models.detection import roi_heads as tv_roi_heads
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.backbone_utils import resnet_fpn_backbone
from torchvision.models.detection.keypoint_rcnn import KeypointRCNNPredictor
from torchvision.models.detection.mask_rcnn import MaskRCNNHeads
from torchvision.models.detection.roi_heads import RoIHeads
from torchvision.models.detection.transform import GeneralizedRCNNTransform
from torchvision.ops import MultiScaleRoIAlign, roi_align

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


def aligned_mask_targets(gt_masks: torch.Tensor, boxes: torch.Tensor, matched_idxs: torch.Tensor,
                         size: int) -> torch.Tensor:
    """The [N, size, size] mask targets of `boxes` (x0, y0, x1, y1 edges) from the image's
    `gt_masks`: each target cell the mask's value at the cell's centre (RoIAlign, aligned)."""
    rois = torch.cat([matched_idxs.to(boxes)[:, None], boxes], dim=1)
    return roi_align(gt_masks[:, None].to(rois), rois, (size, size), 1.0, aligned=True)[:, 0]


@contextlib.contextmanager
def _aligned_targets():
    # torchvision's mask loss calls its module's project_masks_on_boxes by name; the swap is
    # process-wide for one training step (torchvision models trained in other threads would see it)
    theirs = tv_roi_heads.project_masks_on_boxes
    tv_roi_heads.project_masks_on_boxes = aligned_mask_targets
    try:
        yield
    finally:
        tv_roi_heads.project_masks_on_boxes = theirs


class AlignedMaskRoIHeads(RoIHeads):
    """torchvision's RoIHeads whose mask loss takes aligned_mask_targets."""

    def forward(self, *args, **kwargs):
        if not self.training:
            return super().forward(*args, **kwargs)
        with _aligned_targets():
            return super().forward(*args, **kwargs)


def paste_masks(masks: torch.Tensor, boxes: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """[N, 1, M, M] mask probabilities in `boxes` (x0, y0, x1, y1 edges, image pixels) as
    [N, 1, h, w] images: each pixel the mask sampled bilinearly at its centre (i + 0.5), zero
    beyond the mask's outer cells' centres fading over half a cell, as detectron2's paste."""
    h, w = size
    out = masks.new_zeros((len(masks), 1, h, w))
    m = masks.shape[-1]
    for i, (x0, y0, x1, y1) in enumerate(boxes.tolist()):
        bw, bh = max(x1 - x0, 1e-6), max(y1 - y0, 1e-6)
        # the pixels a mask can reach: the box and one cell more each side
        c0, c1 = max(math.floor(x0 - bw / m), 0), min(math.ceil(x1 + bw / m), w)
        r0, r1 = max(math.floor(y0 - bh / m), 0), min(math.ceil(y1 + bh / m), h)
        if c0 >= c1 or r0 >= r1:
            continue
        gx = (torch.arange(c0, c1, dtype=masks.dtype, device=masks.device) + 0.5 - x0) / bw * 2 - 1
        gy = (torch.arange(r0, r1, dtype=masks.dtype, device=masks.device) + 0.5 - y0) / bh * 2 - 1
        grid = torch.stack(torch.meshgrid(gx, gy, indexing="xy"), dim=-1)[None]  # [1, rows, cols, 2]
        out[i, :, r0:r1, c0:c1] = F.grid_sample(masks[i:i + 1], grid, mode="bilinear",
                                                padding_mode="zeros", align_corners=False)[0]
    return out


class AlignedPasteTransform(GeneralizedRCNNTransform):
    """torchvision's transform whose postprocess pastes masks with paste_masks."""

    def postprocess(self, result, image_shapes, original_image_sizes):
        if self.training:
            return result
        masks = [r.pop("masks", None) for r in result]
        result = super().postprocess(result, image_shapes, original_image_sizes)
        for r, m, size in zip(result, masks, original_image_sizes, strict=True):
            if m is not None:
                r["masks"] = paste_masks(m, r["boxes"], size)
        return result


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
    # the same modules, with the mask conventions of the module's docstring (no state of their own)
    model.roi_heads.__class__ = AlignedMaskRoIHeads
    model.transform.__class__ = AlignedPasteTransform
    keypoint_pool = MultiScaleRoIAlign(["0", "1", "2", "3"], output_size=14, sampling_ratio=2)
    model.roi_heads.keypoint_roi_pool = (keypoint_pool if cfg.keypoint_box_scale == 1.0
                                         else ScaledRoIAlign(keypoint_pool, cfg.keypoint_box_scale))
    model.roi_heads.keypoint_head = KeypointHeadGN(backbone.out_channels, tuple(cfg.keypoint_head))
    model.roi_heads.keypoint_predictor = KeypointRCNNPredictor(cfg.keypoint_head[-1], num_keypoints)
    return model
