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
"""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
from PIL import Image
from pycocotools import mask as mask_utils

from graspme_bench.errors import GraspmeError

try:
    import torch
except ImportError as e:  # pragma: no cover - exercised where torch is absent
    raise ImportError("graspme_bench.torch_data needs torch: pip install 'graspme-bench[baseline]'") from e


class GraspmeDataset(torch.utils.data.Dataset):
    def __init__(self, subset_dir: str | Path, class_agnostic: bool = False):
        self.dir = Path(subset_dir)
        try:
            coco = json.loads((self.dir / "annotations.json").read_bytes())
        except OSError:
            raise GraspmeError(f"no annotations.json in {self.dir}") from None
        self.images = coco["images"]
        self.categories = coco["categories"]
        self.num_keypoints = len(coco["categories"][0]["keypoints"])
        self.class_agnostic = class_agnostic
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
        rgb = np.asarray(Image.open(self.dir / im["file_name"]).convert("RGB"), dtype=np.float32) / 255.0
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
        }
        return image, target


def collate(batch):
    """Lists of images and targets, as torchvision's detection models take them."""
    images, targets = zip(*batch, strict=True)
    return list(images), list(targets)


def seed_worker(worker_id: int) -> None:
    """DataLoader worker_init_fn: numpy and random seeded from torch's per-worker seed."""
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)
    random.seed(seed)
