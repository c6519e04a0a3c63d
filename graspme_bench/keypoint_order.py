"""The keypoint order a model is trained on (never the scorer's: it reads the labels as they are).

For a type whose keypoints can be listed either way (`symmetry = "reversible"`: the simple
objects, the can, the apple), the two ends look alike, and a standard pose loss (Ultralytics has
no symmetric one) needs an order it can read off the image. The labels give one (docs/FORMAT.md:
the visible end first, else the left one); `canonical` gives one that depends on the positions
alone: **kp1 is the end further left in the image (smaller x), ties (within 1e-4 px) by the upper
one (smaller y)**. It must be applied after every transform that moves keypoints (a horizontal
flip turns left into right), which is why GraspmeDataset applies it after its transforms.
Only a type's existing keypoints (v > 0, listed first) are reordered; padding stays.
"""

from __future__ import annotations

import numpy as np

ORDERS = ("as-labelled", "canonical")


def reversible_ids(categories: list[dict]) -> set[int]:
    return {c["id"] for c in categories if c.get("symmetry") == "reversible"}


def _key(p) -> tuple[float, float]:
    return round(float(p[0]), 4), round(float(p[1]), 4)


def canonical(kp: np.ndarray) -> np.ndarray:
    """[K, 3] keypoints (x, y, v) of a reversible type, its existing ones reversed when the
    last lies further left (then higher) than the first; a new array."""
    kp = np.array(kp, dtype=np.float64, copy=True)
    k = int((kp[:, 2] > 0).sum())
    if k >= 2 and _key(kp[k - 1]) < _key(kp[0]):
        kp[:k] = kp[:k][::-1]
    return kp


def check_order(order: str) -> str:
    from graspme_bench.errors import OptionError

    if order not in ORDERS:
        raise OptionError(f"unknown keypoint order {order!r}; known: {', '.join(ORDERS)}")
    return order
