"""An Ultralytics pose dataset from a generated dataset folder.

OUT/images/<subset>/NNNNNN.png (hard links where possible), OUT/labels/<subset>/NNNNNN.txt with
one line per object: `class cx cy w h x1 y1 v1 ... xK yK vK`, coordinates normalised by the
image size (9 decimals: exact to 1e-6 px at 512 px), and OUT/data.yaml with `kpt_shape: [K, 3]`,
`flip_idx` (the identity: grasp keypoints have no left/right to swap when an image is flipped)
and the class names.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from graspme_bench.errors import GraspmeError
from graspme_bench.io import write_bytes_atomic


def _link_or_copy(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.exists():
        dst.unlink()
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)


def label_lines(coco: dict, image: dict) -> list[str]:
    w, h = image["width"], image["height"]
    lines = []
    for a in (a for a in coco["annotations"] if a["image_id"] == image["id"]):
        x, y, bw, bh = a["bbox"]
        vals = [(x + bw / 2) / w, (y + bh / 2) / h, bw / w, bh / h]
        kp = a["keypoints"]
        parts = [str(a["category_id"] - 1)] + [f"{v:.9f}" for v in vals]
        for i in range(0, len(kp), 3):
            parts += [f"{kp[i] / w:.9f}", f"{kp[i + 1] / h:.9f}", str(int(kp[i + 2]))]
        lines.append(" ".join(parts))
    return lines


def export_yolo_pose(data: Path, out: Path) -> Path:
    data, out = Path(data), Path(out)
    try:
        meta = json.loads((data / "dataset.json").read_bytes())
    except OSError:
        raise GraspmeError(f"{data} is not a dataset folder (no dataset.json)") from None
    names, k = None, None
    for subset in meta["subsets"]:
        coco = json.loads((data / subset / "annotations.json").read_bytes())
        names = [c["name"] for c in coco["categories"]]
        k = len(coco["categories"][0]["keypoints"])
        for im in coco["images"]:
            stem = Path(im["file_name"]).stem
            _link_or_copy(data / subset / im["file_name"], out / "images" / subset / f"{stem}.png")
            write_bytes_atomic(out / "labels" / subset / f"{stem}.txt",
                               ("\n".join(label_lines(coco, im)) + "\n").encode(), durable=False)
    yaml = [f"# graspme-bench {meta['split']} (seed {meta['seed']}), exported for Ultralytics pose",
            f"path: {out.resolve()}"]
    for subset in ("train", "val", "test"):
        if subset in meta["subsets"]:
            yaml.append(f"{subset}: images/{subset}")
    yaml += [f"kpt_shape: [{k}, 3]", f"flip_idx: [{', '.join(str(i) for i in range(k))}]", "names:"]
    yaml += [f"  {i}: {n}" for i, n in enumerate(names)]
    path = out / "data.yaml"
    write_bytes_atomic(path, ("\n".join(yaml) + "\n").encode())
    return path
