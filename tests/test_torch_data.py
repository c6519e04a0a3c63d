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


def test_transforms_move_keypoints_with_masks(part_ds):
    """After flip + crop + resize (torchvision.transforms.v2), every keypoint still flagged
    visible lies on (or within 1 px of) its own transformed mask, and none lies off the image."""
    pytest.importorskip("torchvision")
    from torchvision.transforms import v2

    from graspme_bench.torch_data import GraspmeDataset

    torch.manual_seed(0)
    # x2: torchvision resizes masks with nearest-neighbour sampling, which for a factor that is
    # not a whole number sits up to half a source pixel off the keypoints it scales exactly
    tf = v2.Compose([v2.RandomHorizontalFlip(p=1.0), v2.RandomCrop(96), v2.Resize(192)])
    from graspme_bench.torch_data import apply_transforms

    # a flip is exact in our continuous coordinates: x -> W - x (torchvision's KeyPoints use W - 1 - x)
    t0 = {"boxes": torch.tensor([[10.0, 20.0, 11.0, 21.0]]),
          "masks": torch.zeros(1, 64, 64, dtype=torch.uint8),
          "keypoints": torch.tensor([[[10.5, 20.5, 2.0]]]), "labels": torch.tensor([1])}
    _, t1 = apply_transforms(v2.RandomHorizontalFlip(p=1.0), torch.rand(3, 64, 64), t0)
    assert t1["keypoints"].tolist() == [[[53.5, 20.5, 2.0]]]
    assert t1["boxes"].tolist() == [[53.0, 20.0, 54.0, 21.0]]
    plain, moved = GraspmeDataset(part_ds), GraspmeDataset(part_ds, transforms=tf)
    checked = demoted = 0
    for i in range(len(plain)):
        img, t = moved[i]
        h, w = img.shape[-2:]
        assert (h, w) == (192, 192) and t["masks"].shape[-2:] == (192, 192)
        before = plain[i][1]["keypoints"][..., 2]
        for j in range(len(t["keypoints"])):
            m = t["masks"][j].bool()
            for x, y, v in t["keypoints"][j].tolist():
                if v != 2:
                    continue
                assert 0 <= x < w and 0 <= y < h
                c, r = int(x), int(y)
                near = m[max(r - 1, 0):r + 2, max(c - 1, 0):c + 2]
                assert near.any(), (i, j, x, y)
                checked += 1
        demoted += int(((before == 2) & (t["keypoints"][..., 2] == 1)).sum())
    assert checked > 20 and demoted > 0  # the crop pushed some visible keypoints off the image


def test_canonical_order_reverses_only_a_reversible_types_existing_keypoints():
    from graspme_bench.keypoint_order import canonical

    kp = np.array([[50.0, 10, 2], [20, 30, 1], [0, 0, 0]])  # last existing end further left
    assert canonical(kp).tolist() == [[20, 30, 1], [50, 10, 2], [0, 0, 0]]  # flags travel, padding stays
    assert canonical(canonical(kp)).tolist() == canonical(kp).tolist()
    tie = np.array([[20.0, 40, 2], [20.00001, 10, 2]])  # the same x within 1e-4: the upper end first
    assert canonical(tie)[0].tolist() == [20.00001, 10, 2]
    assert canonical(np.array([[5.0, 5, 2], [0, 0, 0]])).tolist() == [[5, 5, 2], [0, 0, 0]]


def _left_first(kp) -> bool:
    return kp[0, 0] < kp[1, 0] - 1e-4 or (abs(kp[0, 0] - kp[1, 0]) <= 1e-4 and kp[0, 1] <= kp[1, 1])


@pytest.mark.parametrize("kind", ["flip", "rotate and crop"])
def test_both_orders_hold_after_the_transforms(simple_ds, kind):
    """Every Simple object (all reversible) after a horizontal flip, or a rotation by 35 degrees
    and a crop, is listed as the labels' rule says of the image it is now in (docs/FORMAT.md: the
    visible end first when only one end is visible, else the left end), or with kp1 at its left
    end (canonical); the keypoints are the same points, and the flip did turn labelled left
    ends into right ones (x -> W - x, computed here from the untransformed labels)."""
    import torch
    from torchvision.transforms import v2

    from graspme_bench.torch_data import GraspmeDataset

    t = v2.RandomHorizontalFlip(p=1.0) if kind == "flip" else \
        v2.Compose([v2.RandomRotation(degrees=(35, 35)), v2.CenterCrop(100)])
    raw = GraspmeDataset(simple_ds)
    plain = GraspmeDataset(simple_ds, transforms=t)
    canon = GraspmeDataset(simple_ds, transforms=t, keypoint_order="canonical")
    reversed_by_flip = one_end = 0
    for i in range(len(plain)):
        torch.manual_seed(i)
        img, a = plain[i]
        torch.manual_seed(i)
        _, b = canon[i]
        assert a["reversible"].all() and len(a["reversible"]) == len(a["keypoints"])
        for j, (ka, kb) in enumerate(zip(a["keypoints"].numpy(), b["keypoints"].numpy(), strict=True)):
            assert _left_first(kb), kb
            seen = ka[:, 2] == 2
            if seen[0] != seen[1]:
                assert seen[0], ka  # the visible end first
                one_end += 1
            else:
                assert _left_first(ka), ka
            assert sorted(map(tuple, ka.tolist())) == sorted(map(tuple, kb.tolist()))
            if kind == "flip":
                r = raw[i][1]["keypoints"][j].numpy().copy()
                r[:, 0] = img.shape[-1] - r[:, 0]
                assert sorted(map(tuple, r.tolist())) == sorted(map(tuple, ka.tolist()))
                reversed_by_flip += not np.allclose(r, ka)
    assert one_end > 0
    if kind == "flip":
        assert reversed_by_flip > 0
    with pytest.raises(Exception, match="keypoint order"):
        GraspmeDataset(simple_ds, keypoint_order="sorted")


def test_the_labels_rule_is_the_identity_on_the_labels(simple_ds, part_ds):
    """keypoint_order.labelled, applied to every object of the stored labels, changes nothing:
    it is the rule the labels were written with."""
    import json

    from graspme_bench.keypoint_order import labelled, reversible_ids

    for d in (simple_ds, part_ds):
        coco = json.loads((d / "annotations.json").read_text())
        rev = reversible_ids(coco["categories"])
        k = len(coco["categories"][0]["keypoints"])
        n = 0
        for a in coco["annotations"]:
            if a["category_id"] in rev:
                kp = np.array(a["keypoints"], dtype=np.float64).reshape(k, 3)
                assert labelled(kp).tolist() == kp.tolist()
                n += 1
        assert n > 0 or d == part_ds
