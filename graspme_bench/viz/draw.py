"""Drawing grasp manifolds and keypoints on images (Pillow), shared by every picture we make."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

KEYPOINT_COLORS = [(230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48),
                   (145, 30, 180), (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212)]


def draw_manifold(img: Image.Image, uv: np.ndarray, visibility: np.ndarray | None, manifold: str,
                  width: int = 2, radius: int = 3) -> None:
    """Draw the manifold through `uv` [k, 2] (pixels, COCO continuous coordinates) as black
    lines (a closed outline for surfaces) and the keypoints as dots: filled for v = 2,
    hollow for v = 1, not drawn for v = 0."""
    d = ImageDraw.Draw(img)
    v = np.full(len(uv), 2) if visibility is None else np.asarray(visibility)
    pts = [tuple(map(float, p)) for p, vi in zip(uv, v, strict=True) if vi > 0]
    if len(pts) >= 2:
        d.line(pts + ([pts[0]] if manifold == "surface" and len(pts) > 2 else []),
               fill=(0, 0, 0), width=width, joint="curve")
    for i, (p, vi) in enumerate(zip(uv, v, strict=True)):
        if vi <= 0:
            continue
        x, y = float(p[0]), float(p[1])
        box = (x - radius, y - radius, x + radius, y + radius)
        color = KEYPOINT_COLORS[i % len(KEYPOINT_COLORS)]
        if vi >= 2:
            d.ellipse(box, fill=color, outline=(0, 0, 0))
        else:
            d.ellipse(box, fill=None, outline=color, width=2)


def grid(images: list[Image.Image], columns: int, pad: int = 4,
         background: tuple[int, int, int] = (255, 255, 255)) -> Image.Image:
    """Tile equally sized images on a grid."""
    w, h = images[0].size
    rows = (len(images) + columns - 1) // columns
    out = Image.new("RGB", (columns * (w + pad) + pad, rows * (h + pad) + pad), background)
    for i, im in enumerate(images):
        r, c = divmod(i, columns)
        out.paste(im, (pad + c * (w + pad), pad + r * (h + pad)))
    return out


def label(img: Image.Image, text: str) -> None:
    d = ImageDraw.Draw(img)
    tw = d.textlength(text)
    d.rectangle((2, 2, 8 + tw, 16), fill=(255, 255, 255))
    d.text((5, 3), text, fill=(0, 0, 0))
