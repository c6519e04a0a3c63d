"""`axis`: keypoints along the principal axis of each object's mask, no learning. The geometric
floor a learned keypoint head must beat: the paper says a model "predicts the object's main axis",
and this is that axis read off the mask alone.

For a mask (the ground truth's, or a detector's own with `boxes`), the pixel centres' mean and
principal direction (the covariance's largest eigenvector) give the axis; t_lo and t_hi are the
10th and 90th percentiles of the pixels' positions along it (the object's ends, less what rounds
off). A `line` type's k keypoints are spaced evenly from t_lo to t_hi; a `surface` type's k = 4
are the corners, in order around, of the rectangle that spans the same percentiles along the axis
and across it. A detection without a mask stands for its box. Keypoints v = 2 for the type's own,
0 for its padding; the score is the detection's (1 for the ground truth)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspme_bench.baselines.options import Option
from graspme_bench.errors import GraspmeError
from graspme_bench.score.groundtruth import load_ground_truth

SPAN = (10.0, 90.0)  # percentiles of the mask along (and across) its axis


def _mask(segmentation, h: int, w: int) -> np.ndarray:
    from pycocotools import mask as mask_utils

    rle = segmentation
    if isinstance(rle, dict) and isinstance(rle.get("counts"), list):
        rle = mask_utils.frPyObjects(rle, h, w)
    elif isinstance(rle, dict) and isinstance(rle.get("counts"), str):
        rle = {"size": rle["size"], "counts": rle["counts"].encode()}
    return mask_utils.decode(rle).astype(bool)


def axis_points(pixels: np.ndarray, k: int, manifold: str) -> np.ndarray:
    """k points [k, 2] (x, y) on the principal axis of `pixels` [n, 2] (pixel centres)."""
    centre = pixels.mean(axis=0)
    d = pixels - centre
    if len(pixels) < 2 or not np.any(d):
        return np.repeat(centre[None], k, axis=0)
    _, vecs = np.linalg.eigh(d.T @ d)
    along, across = vecs[:, 1], vecs[:, 0]  # eigh: ascending eigenvalues
    if along[0] < 0 or (along[0] == 0 and along[1] < 0):  # one direction for either sign eigh gives
        along = -along
    across = np.array([-along[1], along[0]])
    a_lo, a_hi = np.percentile(d @ along, SPAN)
    if manifold == "surface" and k == 4:
        c_lo, c_hi = np.percentile(d @ across, SPAN)
        corners = [(a_lo, c_lo), (a_hi, c_lo), (a_hi, c_hi), (a_lo, c_hi)]
        return np.array([centre + a * along + c * across for a, c in corners])
    t = np.linspace(a_lo, a_hi, k) if k > 1 else np.array([(a_lo + a_hi) / 2])
    return centre + t[:, None] * along


class AxisKeypoints:
    name = "axis"
    description = "keypoints along each mask's principal axis (of the ground truth, or of a detector's masks)"
    options = (
        Option("masks", str, "ground_truth", "Whose masks: ground_truth, or predictions (those of --boxes).",
               choices=("ground_truth", "predictions")),
        Option("boxes", Path, help="A predictions file: its detections' masks (a detection without one "
               "stands for its box), scores and categories instead of the ground truth's."),
    )

    def predict(self, subset_dir: Path, options: dict) -> list[dict]:
        gt = load_ground_truth(Path(subset_dir))
        boxes_file = options["boxes"]
        if (options["masks"] == "predictions") != (boxes_file is not None):
            raise GraspmeError("axis: --masks predictions goes with --boxes PREDS (the detections whose "
                               "masks it reads), --masks ground_truth without it")
        if boxes_file is not None:
            from graspme_bench.score.api import load_predictions

            dets = load_predictions(Path(boxes_file), gt).records
            if not dets:
                raise GraspmeError(f"{boxes_file} has no predictions")
        else:
            dets = [{**a, "score": 1.0} for a in gt.coco["annotations"]]
        return [_along_axis(d, gt.images[d["image_id"]], gt.categories[d["category_id"]], gt.num_keypoints)
                for d in dets]

    def image_predictor(self, subset_dir: Path, options: dict):
        """clutter's hook: the axis of each mask of the image's ground truth."""
        if options["masks"] != "ground_truth" or options["boxes"] is not None:
            raise GraspmeError("axis in clutter reads the masks of each image's ground truth: leave out "
                               "--masks and --boxes (a predictions file holds none for the images "
                               "clutter renders)")

        def predict(obs):
            cats = {c["id"]: c for c in obs.categories}
            K = len(obs.categories[0]["keypoints"])
            return [{**_along_axis({**a, "score": 1.0}, obs.image, cats[a["category_id"]], K),
                     "instance_id": a["segmentation_id"]} for a in obs.truth]
        return predict


def _along_axis(d: dict, im: dict, cat: dict, K: int) -> dict:
    """One detection's record: k keypoints on the axis of its mask (or its box)."""
    k = int(cat.get("num_object_keypoints", K))
    if d.get("segmentation") is not None:
        ys, xs = np.nonzero(_mask(d["segmentation"], im["height"], im["width"]))
        pixels = np.stack([xs, ys], axis=1) + 0.5
    else:
        pixels = np.zeros((0, 2))
    if len(pixels) == 0:  # no mask (or an empty one): its box's corners stand for it
        x, y, w, h = d["bbox"]
        pixels = np.array([[x, y], [x + w, y], [x, y + h], [x + w, y + h]], float)
    pts = axis_points(pixels, k, cat.get("manifold", "line"))
    kps = np.zeros((K, 3))
    kps[:k, :2], kps[:k, 2] = pts, 2
    rec = {"image_id": d["image_id"], "category_id": d["category_id"], "score": float(d["score"]),
           "bbox": [float(v) for v in d["bbox"]],
           "keypoints": [round(float(v), 3) for v in kps.reshape(-1)]}
    if d.get("segmentation") is not None:
        rec["segmentation"] = d["segmentation"]
    return rec


plugin = AxisKeypoints()
