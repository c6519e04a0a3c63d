"""A torch Dataset over a generated subset, with torchvision detection targets.

    from graspme_bench.torch_data import GraspmeDataset, collate, seed_worker
    ds = GraspmeDataset("data/part/train", class_agnostic=True)
    loader = torch.utils.data.DataLoader(ds, batch_size=4, collate_fn=collate,
                                         worker_init_fn=seed_worker,
                                         generator=torch.Generator().manual_seed(0))

Each item is `(image, target)`: image FloatTensor[3, H, W] in [0, 1]; target with
`boxes` FloatTensor[N, 4] (x1, y1, x2, y2, pixels), `labels` Int64Tensor[N] (category ids, or 1
when class-agnostic), `masks` UInt8Tensor[N, H, W], `keypoints` FloatTensor[N, K, 3]
(x, y, visibility; torchvision's keypoint loss uses only v > 0, so padding is ignored),
`image_id` and `area`. Needs torch (the `[baseline]` extra); importing it without torch says so.

`transforms`: a `torchvision.transforms.v2` callable, e.g. `v2.Compose([v2.RandomHorizontalFlip(),
v2.RandomResizedCrop(384)])`. It is given `(image, target)` as tv_tensors (Image, BoundingBoxes
XYXY, Mask, and the keypoints: see apply_transforms) and moves them together; the keypoints'
visibility is kept beside their coordinates and joined again after it: a keypoint the transform moved off the
image is no longer v = 2 (it becomes 1, as one outside the frame is in the labels). Boxes a crop
makes empty are left for the user to drop (after the dataset: `v2.SanitizeBoundingBoxes` would
drop boxes without their keypoints, and is refused). Note that
torchvision resizes masks by nearest-neighbour sampling: by a factor that is not a whole number,
the masks then sit up to half a source pixel off the keypoints, which it scales exactly.
"""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
from pycocotools import mask as mask_utils

from graspme_bench.dataset.layout import read_annotations, read_image
from graspme_bench.errors import GraspmeError, MissingDependency

try:
    import torch
except ImportError:  # pragma: no cover - exercised where torch is absent
    raise MissingDependency("torch (for graspme_bench.torch_data)", "baseline") from None


class GraspmeDataset(torch.utils.data.Dataset):
    def __init__(self, subset_dir: str | Path, class_agnostic: bool = False, transforms=None,
                 keypoint_order: str = "as-labelled"):
        """keypoint_order of the reversible types, restored after the transforms (a flip turns
        left into right): "as-labelled" (the labels' rule: the visible end first when only one
        is, else the end further left) or "canonical" (the end further left, ties the upper);
        graspme_bench/keypoint_order.py. target["reversible"] says which objects it applies to."""
        from graspme_bench.keypoint_order import check_order

        self.dir = Path(subset_dir)
        self.transforms = transforms
        self.keypoint_order = check_order(keypoint_order)
        coco = read_annotations(self.dir)
        self.images = coco["images"]
        self.categories = coco["categories"]
        self.num_keypoints = len(coco["categories"][0]["keypoints"])
        self.class_agnostic = class_agnostic
        from graspme_bench.keypoint_order import reversible_ids

        self._reversible = reversible_ids(coco["categories"])
        self._anns: dict[int, list] = {}
        for a in coco["annotations"]:
            self._anns.setdefault(a["image_id"], []).append(a)

    @property
    def num_classes(self) -> int:
        """Classes including the background (torchvision's convention)."""
        return 2 if self.class_agnostic else len(self.categories) + 1

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int):
        im = self.images[i]
        rgb = np.asarray(read_image(self.dir, im["file_name"]).convert("RGB"), dtype=np.float32) / 255.0
        image = torch.from_numpy(rgb).permute(2, 0, 1).contiguous()
        anns = self._anns.get(im["id"], [])
        k, h, w = self.num_keypoints, im["height"], im["width"]
        xyxy = [[a["bbox"][0], a["bbox"][1], a["bbox"][0] + a["bbox"][2], a["bbox"][1] + a["bbox"][3]]
                for a in anns]
        boxes = torch.tensor(xyxy, dtype=torch.float32).reshape(-1, 4)
        masks = np.stack([mask_utils.decode(a["segmentation"]) for a in anns]) if anns else \
            np.zeros((0, h, w), np.uint8)
        target = {
            "boxes": boxes,
            "labels": torch.tensor([1 if self.class_agnostic else a["category_id"] for a in anns],
                                   dtype=torch.int64),
            "masks": torch.from_numpy(masks),
            "keypoints": torch.tensor([a["keypoints"] for a in anns], dtype=torch.float32).reshape(-1, k, 3),
            "image_id": im["id"],
            "area": torch.tensor([a["area"] for a in anns], dtype=torch.float32),
            # whose keypoints are listed in an order read off the image (keypoint_order.py), to
            # restore after a transform that moves them
            "reversible": torch.tensor([a["category_id"] in self._reversible for a in anns],
                                       dtype=torch.bool),
        }
        if self.transforms is not None:
            image, target = apply_transforms(self.transforms, image, target)
        if self.transforms is not None or self.keypoint_order == "canonical":
            from graspme_bench.keypoint_order import reorder

            kp = reorder(target["keypoints"].numpy(), target["reversible"].tolist(), self.keypoint_order)
            target["keypoints"] = torch.from_numpy(kp.astype(np.float32))
        return image, target


def apply_transforms(transforms, image, target: dict):
    """Run a torchvision.transforms.v2 callable on an (image, target) pair of this module's
    form: boxes, masks and keypoint coordinates move with the image as tv_tensors; visibility
    rides beside them, and a keypoint that ends outside the image loses v = 2.

    The keypoints travel as zero-size BoundingBoxes (never clamped), not as tv_tensors.KeyPoints:
    torchvision 0.29 flips KeyPoints as pixel indices (x -> W - 1 - x) but resizes them as
    continuous coordinates (x -> s x); ours are continuous (docs/FORMAT.md), and boxes are moved
    in continuous coordinates by every transform (flip x -> W - x)."""
    from torchvision import tv_tensors

    h, w = image.shape[-2:]
    kp = target["keypoints"]
    n, k = kp.shape[:2]
    xy = kp[..., :2].reshape(-1, 2)
    wrapped = {**target,
               "boxes": tv_tensors.BoundingBoxes(target["boxes"], format="XYXY", canvas_size=(h, w)),
               "masks": tv_tensors.Mask(target["masks"]),
               "keypoints": tv_tensors.BoundingBoxes(torch.cat([xy, xy], dim=1), format="XYXY",
                                                     canvas_size=(h, w), clamping_mode=None),
               "visibility": kp[..., 2].clone()}
    image, out = transforms(tv_tensors.Image(image), wrapped)
    if len(out["boxes"]) != n:
        raise GraspmeError("the transforms dropped objects (SanitizeBoundingBoxes?); keypoints are "
                           "kept per object: drop empty boxes after GraspmeDataset instead")
    h, w = image.shape[-2:]
    xy = out["keypoints"].as_subclass(torch.Tensor)[:, :2].reshape(n, k, 2)
    v = out.pop("visibility")
    outside = (xy[..., 0] < 0) | (xy[..., 0] >= w) | (xy[..., 1] < 0) | (xy[..., 1] >= h)
    v = torch.where((v == 2) & outside, torch.ones_like(v), v)
    out["keypoints"] = torch.cat([xy, v[..., None]], dim=-1)
    out["boxes"] = out["boxes"].as_subclass(torch.Tensor)
    out["masks"] = out["masks"].as_subclass(torch.Tensor)
    return image.as_subclass(torch.Tensor), out


def collate(batch):
    """Lists of images and targets, as torchvision's detection models take them."""
    images, targets = zip(*batch, strict=True)
    return list(images), list(targets)


def seed_worker(worker_id: int) -> None:
    """DataLoader worker_init_fn: numpy and random seeded from torch's per-worker seed."""
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)
    random.seed(seed)
