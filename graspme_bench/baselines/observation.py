"""What a plugin's per-image hook is shown: one rendered view of a scene as it stands now.

`graspme-bench clutter` (grasp/clutter.py) renders a scene, asks the plugin for predictions on
that one image, executes the best-scored grasp, removes what it lifted and renders again; the
hook sees each of those images in turn. A plugin offers the hook as

    image_predictor(subset_dir: Path, options: dict) -> Callable[[Observation], list[dict]]

called once per worker process (load a model there), whose result is called once per image and
returns COCO results records for that image (category_id, score, keypoints; bbox and
segmentation optional), as `predict` does for a subset. Its predictions must be a function of
the observation alone (no state carried from one image to the next), so that a report does not
depend on which scenes a worker ran before. docs/PLUGINS.md shows one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Observation:
    scene_index: int
    attempt: int  # how many grasps were executed in this scene before this image (0: the first)
    image: dict  # the COCO image entry: id, width, height, K, world_to_camera, near, far, depth_scale
    rgb: np.ndarray  # [H, W, 3] uint8, as the dataset's PNG would hold it
    depth: np.ndarray  # [H, W] float64, metres along the optical axis, in the PNG's 0.1 mm steps
    # The ground truth of this image: the COCO annotations of the objects it shows. Privileged:
    # for the baselines that read the ground truth (oracle, random, axis), never for a method
    # that is scored; a record may name the object it is for with `instance_id` (the
    # annotation's `segmentation_id`), and naming one no longer on the table is an error.
    truth: tuple[dict, ...]
    categories: tuple[dict, ...]

    @property
    def image_id(self) -> int:
        return int(self.image["id"])
