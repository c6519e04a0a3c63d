"""torchvision's Mask R-CNN with a keypoint branch in the same ROI heads: one model predicts
class, box, mask and K keypoints. Built from scratch (no weights can be downloaded): the
backbone's norm layers are trainable BatchNorm (the frozen ones torchvision uses for fine-tuning
would keep their random statistics), all layers trainable."""

from __future__ import annotations

import torch
from torchvision.models.detection import MaskRCNN
from torchvision.models.detection.backbone_utils import resnet_fpn_backbone
from torchvision.models.detection.keypoint_rcnn import KeypointRCNNHeads, KeypointRCNNPredictor
from torchvision.ops import MultiScaleRoIAlign

from graspme_bench.baselines.maskrcnn.config import MaskRCNNConfig


def build_model(cfg: MaskRCNNConfig, *, num_classes: int, num_keypoints: int) -> MaskRCNN:
    """Mask R-CNN + keypoint head. num_classes counts the background (2 when class-agnostic)."""
    backbone = resnet_fpn_backbone(backbone_name=cfg.backbone, weights=None,
                                   norm_layer=torch.nn.BatchNorm2d, trainable_layers=5)
    model = MaskRCNN(backbone, num_classes=num_classes, min_size=cfg.image_size, max_size=cfg.image_size,
                     rpn_batch_size_per_image=cfg.rpn_batch_size_per_image,
                     box_batch_size_per_image=cfg.box_batch_size_per_image, box_detections_per_img=100)
    model.roi_heads.keypoint_roi_pool = MultiScaleRoIAlign(["0", "1", "2", "3"], output_size=14,
                                                           sampling_ratio=2)
    model.roi_heads.keypoint_head = KeypointRCNNHeads(backbone.out_channels, tuple([512] * 8))
    model.roi_heads.keypoint_predictor = KeypointRCNNPredictor(512, num_keypoints)
    return model
