"""What the leaderboard's two kinds of entry (leaderboard.py: methods scored on the images;
planner_board.py: grasp planners) share: entry file names, finding official data, the grasp
track's columns."""

from __future__ import annotations

import json
import re
from pathlib import Path


def slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "method"


def find_subset(data: Path, split: str, subset: str) -> Path | None:
    """<data>/<split>/<subset>, or <data>/<subset> when data is a dataset folder of `split`."""
    from graspme_bench.dataset.layout import DATASET_FILE, is_dataset, is_subset

    for ds in (data / split, data):
        if is_dataset(ds) and is_subset(ds / subset):
            if json.loads((ds / DATASET_FILE).read_bytes()).get("split") == split:
                return ds / subset
    return None


# The grasp track (grasp/official.py): held % with its 95 % interval over objects.
GRASP_COLUMNS = [("held_all", "grasps held % (all objects)"), ("held_matched", "held % (matched)"),
                 ("ceiling_all", "ceiling % (truth)"), ("floor_all", "floor % (random)")]


def grasp_cells(e: dict) -> list[str]:
    figures = (e.get("grasps") or {}).get("figures") or {}
    out = []
    for k, _ in GRASP_COLUMNS:
        f = figures.get(k)
        out.append("–" if not f else f"{f['held']:.1f} ({f['ci95'][0]:.1f}-{f['ci95'][1]:.1f})")
    return out
