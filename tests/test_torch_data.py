"""The torch Dataset: targets match the COCO labels (skipped without torch)."""

import json

import numpy as np
import pytest
from pycocotools import mask as mask_utils

torch = pytest.importorskip("torch", reason="torch is not installed (pip install 'graspme-bench[baseline]')")


def test_items_match_the_annotations(part_ds):
    from graspme_bench.torch_data import GraspmeDataset, collate

    ds = GraspmeDataset(part_ds)
    coco = json.loads((part_ds / "annotations.json").read_text())
    assert len(ds) == len(coco["images"]) and ds.num_classes == 9
    image, t = ds[2]
    im = coco["images"][2]
    anns = [a for a in coco["annotations"] if a["image_id"] == im["id"]]
    assert image.shape == (3, im["height"], im["width"]) and 0 <= image.min() and image.max() <= 1
    assert t["boxes"].shape == (len(anns), 4) and t["keypoints"].shape == (len(anns), 10, 3)
    for j, a in enumerate(anns):
        x, y, w, h = a["bbox"]
        assert torch.allclose(t["boxes"][j], torch.tensor([x, y, x + w, y + h]))
        assert (t["masks"][j].numpy() == mask_utils.decode(a["segmentation"])).all()
        assert np.allclose(t["keypoints"][j].numpy().reshape(-1), a["keypoints"])
        assert t["labels"][j] == a["category_id"]
    images, targets = collate([ds[0], ds[1]])
    assert len(images) == len(targets) == 2


def test_class_agnostic_labels(part_ds):
    from graspme_bench.torch_data import GraspmeDataset

    ds = GraspmeDataset(part_ds, class_agnostic=True)
    assert ds.num_classes == 2 and set(ds[0][1]["labels"].tolist()) == {1}


def test_the_dataset_trains_torchvision_keypoint_rcnn_one_step(part_ds):
    """Targets are accepted as they are by a torchvision detection model (loss is finite)."""
    torchvision = pytest.importorskip("torchvision")
    from graspme_bench.torch_data import GraspmeDataset, collate

    torch.manual_seed(0)
    ds = GraspmeDataset(part_ds, class_agnostic=True)
    model = torchvision.models.detection.keypointrcnn_resnet50_fpn(
        weights=None, weights_backbone=None, num_classes=2, num_keypoints=10, min_size=128, max_size=128)
    model.train()
    images, targets = collate([ds[0], ds[1]])
    targets = [{k: v for k, v in t.items() if k in ("boxes", "labels", "keypoints")} for t in targets]
    losses = model(images, targets)
    assert all(torch.isfinite(v) for v in losses.values()) and "loss_keypoint" in losses
