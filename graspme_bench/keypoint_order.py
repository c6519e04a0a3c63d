"""The keypoint order of reversible types: the labels' rule, and the orders a model is trained on
(never the scorer's: it reads the labels as they are).

For a type whose keypoints can be listed either way (`symmetry = "reversible"`: the simple
objects, the can, the apple), the two ends look alike, and a standard pose loss (Ultralytics has
no symmetric one) needs an order it can read off the image. The labels give one (docs/FORMAT.md:
the visible end first, else the left one); `canonical` gives one that depends on the positions
alone: **kp1 is the end further left in the image (smaller x), ties (within 1e-4 px) by the upper
one (smaller y)**. It must be applied after every transform that moves keypoints (a horizontal
flip turns left into right), which is why GraspmeDataset applies it after its transforms.
Only a type's existing keypoints (v > 0, listed first) are reordered; padding stays.

The labels' own rule (`reads_backwards`, docs/FORMAT.md) also reads the order off the image, so
it too must be restored after a flip (`labelled`): a flipped object listed left end first would
otherwise be listed right end first, and a model trained on both learns the middle.
"""

from __future__ import annotations

import numpy as np

ORDERS = ("as-labelled", "canonical")


def reversible_ids(categories: list[dict]) -> set[int]:
    return {c["id"] for c in categories if c.get("symmetry") == "reversible"}


def _key(p) -> tuple[float, float]:
    return round(float(p[0]), 4), round(float(p[1]), 4)


def reads_backwards(uv: np.ndarray, vis: np.ndarray) -> bool:
    """Whether a reversible type's keypoints [k, 2] (flags [k]) are listed from the end the
    image puts second: the order must be one a model can read off the image, since the two
    ends look alike. The first keypoint is the visible end when only one end is (v = 2; the
    paper's symmetric swap), else the end further left in the image (smaller x as stored, to
    1e-4 px, then smaller y)."""
    first, last = vis[0] == 2, vis[-1] == 2
    if first != last:
        return bool(last)
    return _key(uv[-1]) < _key(uv[0])


def labelled(kp: np.ndarray) -> np.ndarray:
    """[K, 3] keypoints (x, y, v) of a reversible type in the labels' order (`reads_backwards`),
    its existing ones reversed where a transform (a flip) left them the other way; a new array.
    The identity on keypoints as labelled."""
    kp = np.array(kp, dtype=np.float64, copy=True)
    k = int((kp[:, 2] > 0).sum())
    if k >= 2 and reads_backwards(kp[:k, :2], kp[:k, 2]):
        kp[:k] = kp[:k][::-1]
    return kp


def reorder(keypoints: np.ndarray, reversible, order: str) -> np.ndarray:
    """[N, K, 3] keypoints of N objects, each reversible one put in `order` ("as-labelled": the
    labels' rule, "canonical"); the others as they are."""
    rule = labelled if order == "as-labelled" else canonical
    out = np.array(keypoints, dtype=np.float64, copy=True)
    for j, rev in enumerate(reversible):
        if rev:
            out[j] = rule(out[j])
    return out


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
