"""`oracle`: the ground truth as predictions. Scores 100 on every AP and IoU, 0 on mDist; a
check of the scorer, and the ceiling of the leaderboard."""

from __future__ import annotations

from pathlib import Path

from graspme_bench.score.groundtruth import load_ground_truth


class Oracle:
    name = "oracle"
    description = "ground truth as predictions (must score 100)"
    options = ()

    def predict(self, subset_dir: Path, options: dict) -> list[dict]:
        gt = load_ground_truth(Path(subset_dir))
        return [_record(a) for a in gt.coco["annotations"]]

    def image_predictor(self, subset_dir: Path, options: dict):
        """clutter's hook: the image's own ground truth, each record naming its object."""
        return lambda obs: [{**_record(a), "instance_id": a["segmentation_id"]} for a in obs.truth]


def _record(a: dict) -> dict:
    return {"image_id": a["image_id"], "category_id": a["category_id"], "score": 1.0,
            "bbox": a["bbox"], "segmentation": a["segmentation"], "keypoints": a["keypoints"]}


plugin = Oracle()
