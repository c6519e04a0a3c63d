"""Shared helpers for the dataset tests."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
from PIL import Image


def tree_digest(root: Path) -> dict[str, str]:
    """SHA-256 of every file below root, by relative path."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def load_coco(subset_dir: Path) -> dict:
    return json.loads((subset_dir / "annotations.json").read_text())


def read_png(path: Path) -> np.ndarray:
    return np.array(Image.open(path))


# A minimal valid object definition, for tests that break it on purpose.
STICK_DEF = """
name = "stick"
set = "simple"
manifold = "line"
symmetry = "reversible"
[params]
length = [0.1, 0.2]
[[parts]]
kind = "box"
size = ["length", 0.02, 0.02]
[[keypoints]]
at = ["-length/2", 0, 0]
[[keypoints]]
at = ["length/2", 0, 0]
"""
