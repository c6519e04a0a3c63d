"""`graspme-bench show`: scenes with their labels (and predictions beside them), as in the
paper's figures: masks tinted, boxes, keypoints (filled when visible, hollow when hidden) and
the grasp manifold in black (an outline for surfaces)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw
from pycocotools import mask as mask_utils

from graspme_bench.dataset.layout import read_annotations, read_image, scene_index
from graspme_bench.errors import GraspmeError
from graspme_bench.viz.draw import draw_manifold, grid, label

VIEWS = ("rgb", "depth", "segmentation")
PALETTE = np.array([(230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48),
                    (145, 30, 180), (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212),
                    (0, 128, 128), (170, 110, 40)], dtype=np.float64)
# a perceptual ramp (dark blue -> green -> yellow), interpolated
_RAMP = np.array([(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)], float)


def colormap(x: np.ndarray) -> np.ndarray:
    """Values in [0, 1] [H, W] to RGB uint8 [H, W, 3]."""
    t = np.clip(x, 0, 1) * (len(_RAMP) - 1)
    i = np.minimum(t.astype(int), len(_RAMP) - 2)
    f = (t - i)[..., None]
    return ((1 - f) * _RAMP[i] + f * _RAMP[i + 1]).astype(np.uint8)


def base_image(subset_dir: Path, image: dict, view: str) -> Image.Image:
    if view == "rgb":
        return read_image(subset_dir, image["file_name"]).convert("RGB")
    if view == "segmentation":
        seg = np.asarray(read_image(subset_dir, image["segmentation_file"]))
        rgb = np.where(seg[..., None] > 0, PALETTE[(seg.astype(int) - 1) % len(PALETTE)], 40.0)
        return Image.fromarray(rgb.astype(np.uint8))
    depth = np.asarray(read_image(subset_dir, image["depth_file"])).astype(np.float64)
    depth *= image["depth_scale"] / 1000.0  # metres
    valid = depth < image["far"] * 0.999
    lo, hi = (depth[valid].min(), depth[valid].max()) if valid.any() else (0.0, 1.0)
    img = Image.fromarray(colormap(1 - (depth - lo) / max(hi - lo, 1e-6)))  # near is bright
    _scale_bar(img, lo, hi)
    return img


def _scale_bar(img: Image.Image, lo: float, hi: float) -> None:
    """A vertical colour bar with its range in metres at the right edge: near (bright) on top."""
    w, h = img.size
    bar_h, bar_w = h // 2, max(8, w // 40)
    ramp = colormap(np.linspace(1, 0, bar_h)[:, None].repeat(bar_w, axis=1))
    x0, y0 = w - bar_w - 6, h // 4
    img.paste(Image.fromarray(ramp), (x0, y0))
    d = ImageDraw.Draw(img)
    for y, v in ((y0, lo), (y0 + bar_h - 10, hi)):
        text = f"{v:.2f} m"
        tw = d.textlength(text)
        d.rectangle((x0 - tw - 6, y - 1, x0 - 2, y + 11), fill=(255, 255, 255))
        d.text((x0 - tw - 4, y), text, fill=(0, 0, 0))
    d.text((x0 - 30, y0 - 14), "depth", fill=(255, 255, 255))


def overlay(img: Image.Image, objects: list[dict], cats: dict[int, dict], masks: bool = True) -> Image.Image:
    """Tint masks, draw boxes, keypoints and manifolds of `objects` (annotations or predictions)."""
    arr = np.asarray(img).astype(np.float64)
    for n, o in enumerate(objects):
        if masks and "segmentation" in o:
            m = mask_utils.decode(o["segmentation"]).astype(bool)
            arr[m] = 0.6 * arr[m] + 0.4 * PALETTE[n % len(PALETTE)]
    out = Image.fromarray(arr.astype(np.uint8))
    d = ImageDraw.Draw(out)
    for n, o in enumerate(objects):
        color = tuple(int(c) for c in PALETTE[n % len(PALETTE)])
        if "bbox" in o:
            x, y, w, h = o["bbox"]
            d.rectangle((x, y, x + w, y + h), outline=color, width=2)
        if "keypoints" in o:
            cat = cats.get(o["category_id"], {})
            k = cat.get("num_object_keypoints", len(o["keypoints"]) // 3)
            kp = np.asarray(o["keypoints"], float).reshape(-1, 3)[:k]
            draw_manifold(out, kp[:, :2], kp[:, 2], cat.get("manifold", "line"),
                          width=max(2, img.size[0] // 256), radius=max(3, img.size[0] // 128))
    return out


def parse_images(spec: str) -> list[int]:
    """'17', '0-15' or '1,4,9' to image ids."""
    ids: list[int] = []
    try:
        for part in spec.split(","):
            if "-" in part:
                a, b = (int(x) for x in part.split("-"))
                if b < a:
                    raise ValueError
                ids += list(range(a, b + 1))
            else:
                ids.append(int(part))
    except ValueError:
        raise GraspmeError(f"images {spec!r}: expected e.g. 17, 0-15 or 1,4,9") from None
    return ids


def draw_grasps(img: Image.Image, trials: list[dict]) -> Image.Image:
    """Each grasp as its closing line between the open fingers' projections and a dot at the
    sampled pixel: green when the object was held, red when not (collided, slipped or missed)."""
    img = img.copy()
    d = ImageDraw.Draw(img)
    for t in trials:
        colour = (40, 200, 60) if t["held"] else (230, 40, 40)
        if "fingers_uv" in t:
            (a, b), (c, e) = t["fingers_uv"]
            d.line([a, b, c, e], fill=colour, width=2)
        if t.get("uv") is None:  # the manifold was not in the image: nothing to draw
            continue
        u, v = t["uv"]
        d.ellipse([u - 2, v - 2, u + 2, v + 2], fill=colour)
    return img


GRASP_SOURCES = {"predictions": "the predictions", "ground_truth": "the ground truth",
                 "random": "random points"}


def grasp_caption(scene: int, method: str, trials: list[dict]) -> str:
    """'0: grasps from the predictions (2/4 held)': the method in words (PIL's default font
    draws a space one pixel wide, so 'predictions grasps' read as one word)."""
    held = sum(bool(t["held"]) for t in trials)
    return f"{scene}: grasps from {GRASP_SOURCES.get(method, method)} ({held}/{len(trials)} held)"


def show(subset_dir: Path, image_ids: list[int], preds_path: Path | None = None, view: str = "rgb",
         score_min: float = 0.5, columns: int | None = None, grasps: list[dict] | None = None,
         grasp_label: str = "predictions") -> Image.Image:
    """Truth (and predictions, grasps) of the scenes `image_ids` names, each by its scene index (the
    file number, 0 to N - 1: what `--images 0-3` means) or by its COCO image id (2000017 is
    scene 17 of test)."""
    subset_dir = Path(subset_dir)
    if view not in VIEWS:
        raise GraspmeError(f"unknown view {view!r}; known: {', '.join(VIEWS)}")
    coco = read_annotations(subset_dir)
    by_index = {scene_index(im["id"]): im for im in coco["images"]}
    by_id = {im["id"]: scene_index(im["id"]) for im in coco["images"]}
    cats = {c["id"]: c for c in coco["categories"]}
    # a COCO image id (as score, predictions and annotations name an image) stands for its scene
    image_ids = [by_id.get(i, i) if i not in by_index else i for i in image_ids]
    for i in image_ids:
        if i not in by_index:
            first = min(by_id) if by_id else 0
            raise GraspmeError(f"no scene {i} in {subset_dir} (it has scenes 0 to {len(by_index) - 1}, "
                               f"image ids {first} to {first + len(by_index) - 1})")
    preds = None
    if preds_path is not None:
        from graspme_bench.score.api import load_predictions
        from graspme_bench.score.groundtruth import load_ground_truth

        preds = load_predictions(Path(preds_path), load_ground_truth(subset_dir)).records
    cells = []
    for n in image_ids:
        im = by_index[n]
        i = im["id"]
        base = base_image(subset_dir, im, view)
        gt = [a for a in coco["annotations"] if a["image_id"] == i]
        cell = overlay(base, gt, cats, masks=view == "rgb")
        label(cell, f"{n}: ground truth")
        cells.append(cell)
        if preds is not None:
            mine = sorted((p for p in preds if p["image_id"] == i and p["score"] >= score_min),
                          key=lambda p: -p["score"])
            pc = overlay(base, mine, cats, masks=view == "rgb")
            label(pc, f"{n}: predictions (score >= {score_min:g})")
            cells.append(pc)
        if grasps is not None:
            mine = [t for t in grasps if t["image_id"] == i]
            gc = draw_grasps(base, mine)
            label(gc, grasp_caption(n, grasp_label, mine))
            cells.append(gc)
    per_cell = 1 + (preds is not None) + (grasps is not None)
    per_row = columns or per_cell * (1 if len(image_ids) == 1 else 2)
    return grid(cells, columns=min(per_row, len(cells)))
