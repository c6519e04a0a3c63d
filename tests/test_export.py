"""Exports decode back to the COCO labels."""

import io
import json
import sys
import types

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from PIL import Image

from graspme_bench.cli import cli
from graspme_bench.export.detectron2 import register_graspme


def test_yolo_pose_labels_decode_to_the_coco_keypoints(tmp_path, part_root):
    out = tmp_path / "yolo"
    r = CliRunner().invoke(cli, ["export", "yolo-pose", str(part_root), str(out)])
    assert r.exit_code == 0, r.output
    yaml = (out / "data.yaml").read_text()
    assert "kpt_shape: [10, 3]" in yaml and "test: images/test" in yaml and "0: banana" in yaml
    coco = json.loads((part_root / "test" / "annotations.json").read_text())
    for im in coco["images"]:
        assert (out / "images" / "test" / f"{im['id']:06d}.png").exists()
        lines = (out / "labels" / "test" / f"{im['id']:06d}.txt").read_text().split("\n")
        anns = [a for a in coco["annotations"] if a["image_id"] == im["id"]]
        rows = [np.array(line.split(), float) for line in lines if line]
        assert len(rows) == len(anns)
        for row, a in zip(rows, anns, strict=True):
            assert int(row[0]) == a["category_id"] - 1
            cx, cy, w, h = row[1:5] * np.array([im["width"], im["height"]] * 2)
            assert np.allclose([cx - w / 2, cy - h / 2, w, h], a["bbox"], atol=1e-4)
            kp = row[5:].reshape(-1, 3)
            ref = np.array(a["keypoints"]).reshape(-1, 3)
            assert np.abs(kp[:, 0] * im["width"] - ref[:, 0]).max() < 1e-4
            assert np.abs(kp[:, 1] * im["height"] - ref[:, 1]).max() < 1e-4
            assert (kp[:, 2] == ref[:, 2]).all()


def test_parquet_export_round_trips_every_label(tmp_path, part_root):
    out = tmp_path / "pq"
    assert CliRunner().invoke(cli, ["export", "parquet", str(part_root), str(out)]).exit_code == 0
    rows = pq.read_table(out / "test" / "shard-00000.parquet").to_pylist()
    coco = json.loads((part_root / "test" / "annotations.json").read_text())
    assert [r["image_id"] for r in rows] == [im["id"] for im in coco["images"]]
    for r in rows:
        assert r["image"] == (part_root / "test" / r["file_name"]).read_bytes()
        assert np.asarray(Image.open(io.BytesIO(r["depth"]))).dtype == np.uint16
        anns = [a for a in coco["annotations"] if a["image_id"] == r["image_id"]]
        assert len(r["objects"]) == len(anns)
        for o, a in zip(r["objects"], anns, strict=True):
            for k in ("id", "category_id", "segmentation_id", "bbox", "bbox_amodal", "area", "num_keypoints",
                      "keypoints_3d"):
                assert o[k] == a[k], k
            assert o["keypoints"] == [float(v) for v in a["keypoints"]]
            assert o["segmentation_counts"] == a["segmentation"]["counts"]


def test_detectron2_registration(tmp_path, part_root, monkeypatch):
    calls = {}
    meta = types.SimpleNamespace(set=lambda **kw: calls.setdefault("meta", kw))
    data = types.ModuleType("detectron2.data")
    data.MetadataCatalog = types.SimpleNamespace(get=lambda name: meta)
    datasets = types.ModuleType("detectron2.data.datasets")
    datasets.register_coco_instances = lambda name, md, ann, root: calls.setdefault("reg", (name, ann, root))
    for name, mod in (("detectron2", types.ModuleType("detectron2")), ("detectron2.data", data),
                      ("detectron2.data.datasets", datasets)):
        monkeypatch.setitem(sys.modules, name, mod)
    register_graspme("gm_part_test", part_root, "test")
    assert calls["reg"][0] == "gm_part_test" and calls["reg"][1].endswith("annotations.json")
    assert len(calls["meta"]["keypoint_names"]) == 10 and calls["meta"]["keypoint_flip_map"] == []
    assert calls["meta"]["keypoint_connection_rules"]


def test_detectron2_missing_says_how(part_root, monkeypatch):
    from graspme_bench.errors import GraspmeError

    monkeypatch.setitem(sys.modules, "detectron2", None)
    with pytest.raises(GraspmeError, match="detectron2 is not installed"):
        register_graspme("x", part_root, "test")
