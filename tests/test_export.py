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
from graspme_bench.specs.registry import get_split


def ultralytics_checks(lines: list[str], nc: int, k: int | None) -> None:
    """The rules Ultralytics' label checker (ultralytics/data/utils.py verify_image_label,
    8.4) applies to one label file; any broken one drops the whole image."""
    rows = [np.array(line.split(), dtype=np.float32) for line in lines if line]
    for r in rows:
        if k is not None:  # pose: 5 + 3K columns, keypoint coordinates normalised
            assert len(r) == 5 + 3 * k, len(r)
            assert r[5:].reshape(-1, 3)[:, :2].max() <= 1
        else:  # segments: a class and at least 3 points, every coordinate normalised
            assert len(r) >= 7 and len(r) % 2 == 1
            assert r[1:].max() <= 1
        assert r.min() >= 0, "negative label values"
        assert r[0] < nc and r[0] == int(r[0])
    assert len({tuple(r) for r in rows}) == len(rows), "duplicate rows are dropped"


def test_yolo_pose_follows_ultralytics_rules_and_decodes(tmp_path, part_root):
    out = tmp_path / "yolo"
    r = CliRunner().invoke(cli, ["export", "yolo-pose", str(part_root), str(out)])
    assert r.exit_code == 0, r.output
    yaml = (out / "data.yaml").read_text()
    assert "kpt_shape: [10, 3]" in yaml and "test: images/test" in yaml and "0: banana" in yaml
    assert "train:" not in yaml and "val:" not in yaml  # only the subsets that exist
    assert f"kpt_oks_sigmas: [{', '.join(['0.05'] * 10)}]" in yaml
    assert "kpt_names:\n  0:\n    - kp1\n" in yaml
    coco = json.loads((part_root / "test" / "annotations.json").read_text())
    for im in coco["images"]:
        w, h = im["width"], im["height"]
        assert (out / "images" / "test" / f"{im['id']:06d}.png").exists()
        lines = (out / "labels" / "test" / f"{im['id']:06d}.txt").read_text().split("\n")
        ultralytics_checks(lines, len(coco["categories"]), 10)
        anns = [a for a in coco["annotations"] if a["image_id"] == im["id"]]
        rows = [np.array(line.split(), float) for line in lines if line]
        assert len(rows) == len(anns)
        for row, a in zip(rows, anns, strict=True):
            assert int(row[0]) == a["category_id"] - 1
            cx, cy, bw, bh = row[1:5] * np.array([w, h] * 2)
            assert np.allclose([cx - bw / 2, cy - bh / 2, bw, bh], a["bbox"], atol=1e-4)
            kp = row[5:].reshape(-1, 3)
            ref = np.array(a["keypoints"]).reshape(-1, 3)
            framed = (ref[:, 2] > 0) & (ref[:, 0] >= 0) & (ref[:, 0] < w) & (ref[:, 1] >= 0) & (ref[:, 1] < h)
            assert np.abs(kp[framed, 0] * w - ref[framed, 0]).max(initial=0) < 1e-4
            assert np.abs(kp[framed, 1] * h - ref[framed, 1]).max(initial=0) < 1e-4
            assert (kp[framed, 2] == ref[framed, 2]).all()
            assert (kp[~framed] == 0).all()  # padding and keypoints off the image: not labelled


def test_yolo_pose_export_says_what_its_labels_cannot_carry(tmp_path, simple_ds):
    """export.json counts the real keypoints the labels leave out (from the label files: `0 0 0`
    where the truth has a keypoint), and its AP_kp ceiling equals the score of the ground truth
    with exactly those keypoints moved to (0, 0), built from the annotations, not the labels.
    The figure must not sit on a knife's edge: a 2-keypoint object with one keypoint left out
    has an OKS of exactly 0.5, COCO's first threshold; with the labels' 9-decimal coordinates it
    fell on either side of 0.5 by machine (69.59 against 68.86). With exact coordinates every
    labelled keypoint's term is exp(0) = 1 on any machine, and those objects count as found at
    0.5 (the ceiling is above the one with them lost entirely)."""
    from graspme_bench.score.api import score_records

    out = tmp_path / "yolo"
    r = CliRunner().invoke(cli, ["export", "yolo-pose", str(simple_ds.parent), str(out)])
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "export.json").read_text())["subsets"]["test"]
    coco = json.loads((simple_ds / "annotations.json").read_text())
    by_image: dict = {}
    for a in coco["annotations"]:
        by_image.setdefault(a["image_id"], []).append(a)
    blank, real, hit, preds = 0, 0, 0, []
    for im in coco["images"]:
        rows = [np.array(x.split(), float) for x in
                (out / "labels" / "test" / f"{im['id']:07d}.txt").read_text().splitlines()]
        for row, a in zip(rows, by_image.get(im["id"], []), strict=True):
            ref = np.array(a["keypoints"], float).reshape(-1, 3)
            lost = (ref[:, 2] > 0) & (row[5:].reshape(-1, 3) == 0).all(axis=1)
            real += int((ref[:, 2] > 0).sum())
            blank += int(lost.sum())
            hit += bool(lost.any())
            kp = ref.copy()
            kp[lost] = 0
            preds.append({"image_id": a["image_id"], "category_id": a["category_id"], "score": 1.0,
                          "bbox": a["bbox"], "keypoints": kp.reshape(-1).tolist()})
    assert summary["keypoints"] == real and summary["keypoints_not_labelled"] == blank
    assert summary["objects_with_keypoints_not_labelled"] == hit
    assert summary["objects"] == len(coco["annotations"])
    assert blank > 0  # Simple's end centres: some lie outside the image
    ceiling = score_records(preds, data=simple_ds)["metrics"]["AP_kp"]
    assert summary["ap_kp_of_the_labels"] == pytest.approx(ceiling, abs=0.01) and ceiling < 100
    # an object with half its keypoints lost is found at OKS 0.5: losing them all scores less
    gone = [{**p, "keypoints": [0.0] * len(p["keypoints"])} if 0 in p["keypoints"][2::3] else p
            for p in preds]
    assert score_records(gone, data=simple_ds)["metrics"]["AP_kp"] < ceiling
    assert "keypoints lie outside the image" in r.output


def test_yolo_pose_canonical_order_lists_the_left_end_first(tmp_path, simple_ds):
    """--keypoint-order canonical on Simple (every type reversible, K = 2): in each label with
    both ends labelled the first lies left of the second, the ends are the labels' own, and
    flip_idx swaps them so that Ultralytics' horizontal flip keeps the order."""
    out, plain = tmp_path / "canon", tmp_path / "plain"
    for folder, extra in ((out, ["--keypoint-order", "canonical"]), (plain, [])):
        r = CliRunner().invoke(cli, ["export", "yolo-pose", str(simple_ds.parent), str(folder), *extra])
        assert r.exit_code == 0, r.output
    assert "flip_idx: [1, 0]" in (out / "data.yaml").read_text()
    assert "flip_idx: [0, 1]" in (plain / "data.yaml").read_text()
    reordered = 0
    for f in sorted((out / "labels" / "test").iterdir()):
        theirs = (plain / "labels" / "test" / f.name).read_text().splitlines()
        for a, b in zip(f.read_text().splitlines(), theirs, strict=True):
            ka, kb = (np.array(x.split()[5:], float).reshape(-1, 3) for x in (a, b))
            if (ka[:, 2] > 0).all():
                assert ka[0, 0] <= ka[1, 0]
            assert sorted(map(tuple, ka.tolist())) == sorted(map(tuple, kb.tolist()))
            reordered += not np.array_equal(ka, kb)
    assert reordered > 0  # some labels list the visible right end first


def test_yolo_pose_keypoints_off_the_image_are_unlabelled():
    from graspme_bench.export.yolo import pose_line

    a = {"category_id": 2, "bbox": [10, 10, 20, 20],
         "keypoints": [-3.0, 20.0, 1, 15.0, 25.0, 2, 64.0, 5.0, 1, 30.0, 30.0, 0]}
    row = np.array(pose_line(a, 64, 64).split(), float)
    assert row[0] == 1 and (row >= 0).all()
    assert row[5:].reshape(-1, 3).tolist() == [[0, 0, 0], [15 / 64, 25 / 64, 2], [0, 0, 0], [0, 0, 0]]


def test_yolo_seg_follows_ultralytics_rules_and_redraws_the_masks(tmp_path, part_root):
    """Each polygon, filled as Ultralytics fills it (boundary pixels included; PIL here, cv2
    there), gives back the object's visible mask."""
    from PIL import ImageDraw
    from pycocotools import mask as mask_utils

    out = tmp_path / "seg"
    r = CliRunner().invoke(cli, ["export", "yolo-seg", str(part_root), str(out)])
    assert r.exit_code == 0, r.output
    yaml = (out / "data.yaml").read_text()
    assert "kpt_shape" not in yaml and "0: banana" in yaml
    coco = json.loads((part_root / "test" / "annotations.json").read_text())
    ious = []
    for im in coco["images"]:
        w, h = im["width"], im["height"]
        lines = (out / "labels" / "test" / f"{im['id']:06d}.txt").read_text().split("\n")
        ultralytics_checks(lines, len(coco["categories"]), None)
        anns = [a for a in coco["annotations"] if a["image_id"] == im["id"]]
        rows = [np.array(line.split(), float) for line in lines if line]
        assert len(rows) == len(anns)
        for row, a in zip(rows, anns, strict=True):
            assert int(row[0]) == a["category_id"] - 1
            pts = row[1:].reshape(-1, 2) * [w, h]
            img = Image.new("1", (w, h), 0)
            ImageDraw.Draw(img).polygon([tuple(p) for p in pts], fill=1)
            mine, ref = np.asarray(img), mask_utils.decode(a["segmentation"]).astype(bool)
            ious.append((mine & ref).sum() / (mine | ref).sum())
    assert min(ious) > 0.6 and np.mean(ious) > 0.9, (min(ious), np.mean(ious))


def test_mask_polygon_pieces_and_holes():
    from PIL import ImageDraw

    from graspme_bench.export.yolo import mask_polygon

    m = np.zeros((40, 40), bool)
    m[5:20, 5:20] = True
    m[9:13, 9:13] = False  # a hole
    m[25:35, 22:38] = True  # a second piece
    poly = mask_polygon(m)
    img = Image.new("1", (40, 40), 0)
    ImageDraw.Draw(img).polygon([tuple(p) for p in poly], fill=1)
    got = np.asarray(img)
    assert (got & m).sum() == m.sum()  # every pixel of the mask is inside the polygon
    assert (got & ~m).sum() <= 0.1 * m.sum()  # a few along the zero-width bridges
    one = np.zeros((8, 8), bool)
    one[2:5, 3:6] = True
    assert sorted(map(tuple, mask_polygon(one).tolist())) == [(3, 2), (3, 4), (5, 2), (5, 4)]


def test_parquet_export_round_trips_every_label(tmp_path, part_root):
    out = tmp_path / "pq"
    assert CliRunner().invoke(cli, ["export", "parquet", str(part_root), str(out)]).exit_code == 0
    # the Hub's file and split names
    assert [p.name for p in (out / "data").iterdir()] == ["test-00000-of-00001.parquet"]
    rows = pq.read_table(out / "data" / "test-00000-of-00001.parquet").to_pylist()
    coco = json.loads((part_root / "test" / "annotations.json").read_text())
    assert [r["image_id"] for r in rows] == [im["id"] for im in coco["images"]]
    for r in rows:
        assert r["image"]["bytes"] == (part_root / "test" / r["file_name"]).read_bytes()
        assert np.asarray(Image.open(io.BytesIO(r["depth"]["bytes"]))).dtype == np.uint16
        anns = [a for a in coco["annotations"] if a["image_id"] == r["image_id"]]
        assert len(r["objects"]) == len(anns)
        for o, a in zip(r["objects"], anns, strict=True):
            for k in ("id", "category_id", "segmentation_id", "bbox", "bbox_amodal", "area", "num_keypoints",
                      "keypoints_3d"):
                assert o[k] == a[k], k
            assert o["category"] == a["category_id"] - 1
            assert o["keypoints"] == [float(v) for v in a["keypoints"]]
            assert o["segmentation_counts"] == a["segmentation"]["counts"]


def test_parquet_export_declares_hugging_face_features_and_a_card(tmp_path, part_root):
    """What `datasets` reads without a cast: the schema's `huggingface` features (Image columns,
    the ClassLabel's names), and the card's YAML header (configs per split, features, license)."""
    import yaml

    out = tmp_path / "pq"
    assert CliRunner().invoke(cli, ["export", "parquet", str(part_root), str(out)]).exit_code == 0
    meta = pq.read_schema(out / "data" / "test-00000-of-00001.parquet").metadata
    feats = json.loads(meta[b"huggingface"])["info"]["features"]
    assert feats["image"] == feats["depth"] == feats["segmentation"] == {"_type": "Image"}
    coco = json.loads((part_root / "test" / "annotations.json").read_text())
    names = [c["name"] for c in coco["categories"]]
    assert feats["objects"]["feature"]["category"] == {"names": names, "_type": "ClassLabel"}
    text = (out / "README.md").read_text()
    header = yaml.safe_load(text.split("---\n")[1])
    assert header["license"] == "mit"
    assert header["configs"] == [{"config_name": "default",
                                  "data_files": [{"split": "test", "path": "data/test-*.parquet"}]}]
    assert [f["name"] for f in header["dataset_info"]["features"]] == list(feats)
    g = header["graspme_bench"]
    assert g["split"] == "part" and g["seed"] == 0 and g["num_keypoints"] == 10 and g["oks_sigma"] == 0.05
    assert g["benchmark_version"] == get_split("part").benchmark_version
    assert g["keypoints"]["banana"] == coco["categories"][0]["keypoints"]
    assert "hager2021graspme" in text


def test_hugging_face_datasets_loads_the_export(tmp_path, part_root):
    datasets = pytest.importorskip("datasets", reason="Hugging Face datasets is not installed")
    out = tmp_path / "pq"
    assert CliRunner().invoke(cli, ["export", "parquet", str(part_root), str(out)]).exit_code == 0
    ds = datasets.load_dataset(str(out))["test"]
    coco = json.loads((part_root / "test" / "annotations.json").read_text())
    assert len(ds) == len(coco["images"])
    assert sum(len(o) for o in ds["objects"]) == len(coco["annotations"])
    row = ds[0]
    assert row["image"].mode == "RGB" and row["depth"].mode.startswith("I")
    assert row["segmentation"].mode == "L"
    assert ds.features["objects"].feature["category"].names == [c["name"] for c in coco["categories"]]


def test_detectron2_registration(tmp_path, part_root, monkeypatch):
    calls = {}
    meta = types.SimpleNamespace(set=lambda **kw: calls.setdefault("meta", kw))
    data = types.ModuleType("detectron2.data")
    data.MetadataCatalog = types.SimpleNamespace(get=lambda name: meta)
    data.DatasetCatalog = types.SimpleNamespace(register=lambda name, fn: calls.setdefault("reg", (name, fn)))
    for name, mod in (("detectron2", types.ModuleType("detectron2")), ("detectron2.data", data)):
        monkeypatch.setitem(sys.modules, name, mod)
    register_graspme("gm_part_test", part_root, "test")
    assert calls["reg"][0] == "gm_part_test"
    m = calls["meta"]
    assert m["keypoint_names"] == [f"kp{i}" for i in range(1, 11)] and m["keypoint_flip_map"] == []
    assert m["keypoint_connection_rules"] and m["thing_classes"][0] == "banana"
    dicts = calls["reg"][1]()  # what detectron2 trains on: our coordinates, exactly
    coco = json.loads((part_root / "test" / "annotations.json").read_text())
    by_id = {a["id"]: a for a in coco["annotations"]}
    got = [a for d in dicts for a in d["annotations"]]
    assert len(got) == len(by_id) and len(dicts) == len(coco["images"])
    ours = [by_id[a["id"]] for a in sorted(coco["annotations"], key=lambda a: (a["image_id"], a["id"]))]
    for g, a in zip(got, ours, strict=True):
        assert g["keypoints"] == [float(v) for v in a["keypoints"]]  # no half-pixel shift
        assert g["bbox"] == a["bbox"] and g["bbox_mode"] == 1 and g["segmentation"] == a["segmentation"]
        assert g["category_id"] == a["category_id"] - 1


def test_detectron2_keypoint_names_of_a_split_that_shares_them(simple_ds):
    from graspme_bench.export.detectron2 import keypoint_metadata

    coco = json.loads((simple_ds / "annotations.json").read_text())
    assert keypoint_metadata(coco)["keypoint_names"] == ["end_a", "end_b"]


def test_detectron2_missing_says_how(part_root, monkeypatch):
    from graspme_bench.errors import GraspmeError

    monkeypatch.setitem(sys.modules, "detectron2", None)
    with pytest.raises(GraspmeError, match="detectron2 is not installed"):
        register_graspme("x", part_root, "test")


# FiftyOne 1.22.1's COCO importer copies every annotation field it does not map itself onto a
# Detection (extra_attrs=True, its default) and refuses a name the Detection class holds: its
# fields and its properties (fiftyone.core.labels.Detection). Read from that version.
FIFTYONE_COCO_MAPPED = {"id", "image_id", "category_id", "bbox", "segmentation", "keypoints", "area",
                        "iscrowd", "score"}
FIFTYONE_DETECTION_RESERVED = {"_cls", "attributes", "bounding_box", "confidence", "id", "index", "label",
                               "mask", "mask_path", "tags", "_id", "field_names", "has_mask", "instance_id"}


def test_annotation_fields_are_ones_fiftyone_takes(part_ds):
    coco = json.loads((part_ds / "annotations.json").read_text())
    extra = {k for a in coco["annotations"] for k in a} - FIFTYONE_COCO_MAPPED
    assert extra and not extra & FIFTYONE_DETECTION_RESERVED, extra & FIFTYONE_DETECTION_RESERVED


def test_parquet_export_names_val_the_hubs_validation(tmp_path, unseen_ds):
    """Our `val` is the Hub's `validation` (the name `datasets` maps to its validation split):
    file names, the card's configs and counts say so, and the rows are val's images (their ids
    1,000,000 + i since benchmark 1.3)."""
    import yaml

    out = tmp_path / "pq"
    r = CliRunner().invoke(cli, ["export", "parquet", str(unseen_ds.parent), str(out)])
    assert r.exit_code == 0, r.output
    files = sorted(p.name for p in (out / "data").iterdir())
    assert files == ["validation-00000-of-00001.parquet"]
    coco = json.loads((unseen_ds / "annotations.json").read_text())
    rows = pq.read_table(out / "data" / files[0]).to_pylist()
    assert [x["image_id"] for x in rows] == [im["id"] for im in coco["images"]]
    assert all(1_000_000 <= x["image_id"] < 2_000_000 for x in rows)
    card = (out / "README.md").read_text()
    head = yaml.safe_load(card.split("---")[1])
    cfg = head["configs"][0]["data_files"]
    assert [d["split"] for d in cfg] == ["validation"] and cfg[0]["path"] == "data/validation-*.parquet"
    info = head["dataset_info"]
    splits = info["splits"]
    assert [(s["name"], s["num_examples"]) for s in splits] == [("validation", len(coco["images"]))]
    # num_bytes (which datasets needs, or it calls the splits field malformed): the Arrow data's
    # size (as read back within 1 %: buffers are laid out anew); download_size: the files'
    back = pq.read_table(out / "data" / files[0]).nbytes
    assert abs(splits[0]["num_bytes"] - back) <= 0.01 * back
    assert info["dataset_size"] == splits[0]["num_bytes"]
    assert info["download_size"] == (out / "data" / files[0]).stat().st_size
