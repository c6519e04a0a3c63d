"""The labels against the image itself, not against the code's own camera convention.

Keypoints, amodal boxes and depth lifting all use the stored K and world_to_camera. These tests
ask the rendered pixels whether that K describes them: a K off by half a pixel (TinyRenderer
samples pixel corners and flips rows) fails both, a whole pixel too."""

import numpy as np
import pytest

from tests.helpers import load_coco, read_png


@pytest.fixture(scope="module")
def isolated_simple(tmp_path_factory):
    from tests.conftest import _generate

    return _generate(tmp_path_factory, "align", "simple", "val", 60) / "val"


def _isolated(coco: dict, size: int) -> list[dict]:
    """Annotations of objects fully in frame whose projected mesh box (2 px margin) touches no
    other object's: their visible mask is their whole silhouette."""
    by_image: dict[int, list[dict]] = {}
    for a in coco["annotations"]:
        by_image.setdefault(a["image_id"], []).append(a)

    def apart(b, c):
        return (b[0] + b[2] < c[0] - 2 or c[0] + c[2] < b[0] - 2
                or b[1] + b[3] < c[1] - 2 or c[1] + c[3] < b[1] - 2)

    out = []
    for anns in by_image.values():
        for a in anns:
            x, y, w, h = a["bbox_amodal"]
            if not (x > 1 and y > 1 and x + w < size - 1 and y + h < size - 1):
                continue
            if all(apart(a["bbox_amodal"], o["bbox_amodal"]) for o in anns if o is not a):
                out.append(a)
    return out


def test_mask_box_agrees_with_projected_mesh_box(isolated_simple):
    """A pixel belongs to the mask when its centre is inside the silhouette, so the mask's box
    edges fall within half a pixel of the projected mesh's, either side: unbiased. Their mean
    offset per side must be ~0 (the half-pixel bug gave +0.50, -0.39, +0.42, -0.51)."""
    coco = load_coco(isolated_simple)
    size = coco["images"][0]["width"]
    objs = _isolated(coco, size)
    assert len(objs) >= 30, len(objs)
    d = []
    for a in objs:
        x0, y0, w, h = a["bbox_amodal"]
        m = a["bbox"]
        d.append([m[0] - x0, m[1] - y0, m[0] + m[2] - (x0 + w), m[1] + m[3] - (y0 + h)])
    d = np.array(d)
    assert np.abs(d).max() < 1.0  # each edge within a pixel, every object
    mean = d.mean(axis=0)
    assert np.abs(mean).max() <= 0.1, f"mask box minus amodal box (l, t, r, b): {mean.round(3)}"


def test_table_pixels_lift_onto_the_table_plane(isolated_simple):
    """Lift the centre of every table pixel with the stored K, world_to_camera and the depth
    PNG: it must land on the table top (z = 0). Sensitive to K along the image's vertical
    (half a pixel puts the points ~0.85 mm off the plane at 128 px); depth is stored to 0.1 mm."""
    coco = load_coco(isolated_simple)
    errs = []
    for im in coco["images"][:20]:
        K, T = np.array(im["K"]), np.array(im["world_to_camera"])
        depth = read_png(isolated_simple / im["depth_file"]).astype(np.float64) * im["depth_scale"] / 1000
        seg = read_png(isolated_simple / im["segmentation_file"])
        rows, cols = np.nonzero((seg == 0) & (depth < 0.99 * im["far"]))
        pix = np.stack([cols + 0.5, rows + 0.5, np.ones(len(rows))], axis=1)
        cam = np.linalg.solve(K, pix.T).T * depth[rows, cols][:, None]
        errs.append(((cam - T[:3, 3]) @ T[:3, :3])[:, 2])
    z = np.concatenate(errs)
    assert len(z) > 10_000
    assert abs(z.mean()) < 1e-4 and np.abs(z).mean() < 2e-4, (z.mean(), np.abs(z).mean())
