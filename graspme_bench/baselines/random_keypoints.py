"""`random`: the paper's Random baseline. For each box (of a detections file given with
`boxes`, or of the ground truth), K keypoints drawn uniformly inside the box. Seeded: the
keypoints of image i come from SeedSequence([seed, i])."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspme_bench.baselines.options import Option
from graspme_bench.errors import GraspmeError
from graspme_bench.score.groundtruth import load_ground_truth


def points_in_box(rng: np.random.Generator, box, k: int) -> np.ndarray:
    """k points [k, 2] uniform inside box (x, y, w, h): the Random baseline's rule."""
    x, y, w, h = box
    return rng.random((k, 2)) * [w, h] + [x, y]


class RandomKeypoints:
    name = "random"
    description = "keypoints uniform inside each box (of a detections file, or of the ground truth)"
    options = (
        Option("boxes", Path, help="Take the boxes of this predictions file instead of the ground truth's."),
        Option("seed", int, 0, "Seed of the keypoints (image i draws from SeedSequence([seed, i])).", min=0),
    )

    def predict(self, subset_dir: Path, options: dict) -> list[dict]:
        gt = load_ground_truth(Path(subset_dir))
        seed, boxes_file = options["seed"], options["boxes"]
        if boxes_file:
            from graspme_bench.score.api import load_predictions

            dets = [r for r in load_predictions(Path(boxes_file), gt).records if "bbox" in r]
            if not dets:
                raise GraspmeError(f"{boxes_file} has no predictions with a bbox")
            boxes = [(d["image_id"], d["category_id"], d["score"], d["bbox"]) for d in dets]
        else:
            boxes = [(a["image_id"], a["category_id"], 1.0, a["bbox"]) for a in gt.coco["annotations"]]
        by_image: dict[int, list] = {}
        for b in boxes:
            by_image.setdefault(b[0], []).append(b)
        out = []
        for image_id in sorted(by_image):
            rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, image_id])))
            out += _in_boxes(rng, image_id, by_image[image_id], gt.num_keypoints)
        return out

    def image_predictor(self, subset_dir: Path, options: dict):
        """clutter's hook: K keypoints in each box of the image's ground truth; attempt a of an
        image draws from SeedSequence([seed, image id, a])."""
        if options["boxes"] is not None:
            raise GraspmeError("random in clutter takes the boxes of each image's ground truth: leave out "
                               "--boxes (a predictions file holds no boxes for the images clutter renders)")
        seed = options["seed"]

        def predict(obs):
            key = [seed, obs.image_id, obs.attempt]
            rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(key)))
            boxes = [(obs.image_id, a["category_id"], 1.0, a["bbox"]) for a in obs.truth]
            k = len(obs.categories[0]["keypoints"])
            return [{**r, "instance_id": a["segmentation_id"]}
                    for r, a in zip(_in_boxes(rng, obs.image_id, boxes, k), obs.truth, strict=True)]
        return predict


def _in_boxes(rng: np.random.Generator, image_id: int, boxes: list, k: int) -> list[dict]:
    out = []
    for _, cid, score, (x, y, w, h) in boxes:
        pts = points_in_box(rng, (x, y, w, h), k)
        kps = np.concatenate([pts, np.ones((k, 1))], axis=1).reshape(-1)
        out.append({"image_id": image_id, "category_id": cid, "score": float(score),
                    "bbox": [float(v) for v in (x, y, w, h)],
                    "keypoints": [round(float(v), 3) for v in kps]})
    return out


plugin = RandomKeypoints()
