"""`graspme-bench convert ultralytics`: Ultralytics' save_json predictions back to ours, checked by
scoring: a results file made from the ground truth the way Ultralytics writes one (class index
+ 1 as 8.4.190 does, or the index itself as older versions did; the keypoints' third value a
confidence; masks from a second model) scores 100."""

import json

import pytest
from click.testing import CliRunner

from graspme_bench.cli import cli
from graspme_bench.score.api import score_file


@pytest.fixture(scope="module")
def yolo(part_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("yolo") / "part-yolo"
    r = CliRunner().invoke(cli, ["export", "yolo-pose", str(part_root), str(out)])
    assert r.exit_code == 0, r.output
    return out


def _ultralytics_files(part_root, tmp_path, base=0):
    """What `yolo pose val save_json=True` and `yolo segment val save_json=True` would write for
    a model that is always right: ids by file stem, category_id = class index (+ base)."""
    coco = json.loads((part_root / "test" / "annotations.json").read_text())
    pose, seg = [], []
    for i, a in enumerate(coco["annotations"]):
        kp = list(a["keypoints"])
        kp[2::3] = [0.93] * (len(kp) // 3)  # Ultralytics' third value: a confidence, padding too
        common = {"image_id": a["image_id"], "category_id": a["category_id"] - 1 + base,
                  "score": round(0.99 - 0.001 * i, 5)}
        pose.append({**common, "bbox": [round(v, 3) for v in a["bbox"]], "keypoints": kp})
        x, y, w, h = a["bbox"]
        seg.append({**common, "bbox": [x + 0.5, y, w, h], "segmentation": a["segmentation"]})
    paths = tmp_path / "pose.json", tmp_path / "seg.json"
    for p, v in zip(paths, (pose, seg), strict=True):
        p.write_text(json.dumps(v))
    return paths


def test_a_perfect_ultralytics_file_converts_to_a_perfect_score(part_root, yolo, tmp_path):
    pose, seg = _ultralytics_files(part_root, tmp_path)
    out = tmp_path / "preds.json"
    r = CliRunner().invoke(cli, ["convert", "ultralytics", str(pose), "--seg", str(seg), "--names",
                                 str(yolo / "data.yaml"), "--data", str(part_root / "test"), "-o", str(out)])
    assert r.exit_code == 0, r.output
    preds = json.loads(out.read_text())
    coco = json.loads((part_root / "test" / "annotations.json").read_text())
    assert len(preds) == len(coco["annotations"]) and all("segmentation" in p for p in preds)
    k = {c["id"]: c["num_object_keypoints"] for c in coco["categories"]}
    for p in preds:  # v = 2 for the type's own keypoints, 0 for padding
        assert p["keypoints"][2::3] == [2] * k[p["category_id"]] + [0] * (10 - k[p["category_id"]])
    m = score_file(out, data=part_root / "test", log=lambda x: None)["metrics"]
    for key in ("AP_manifold", "AP_bb", "AP_segm", "AP_kp", "IoU_clip", "IoU_full", "matched"):
        assert m[key] == pytest.approx(100.0, abs=0.01), key
    # the same file counting classes from 1, as Ultralytics 8.4 writes it (read off the ids by
    # default, told so too): the same predictions; also without the last class in it
    (tmp_path / "one").mkdir()
    pose1, seg1 = _ultralytics_files(part_root, tmp_path / "one", 1)
    rows = json.loads(pose1.read_text())
    top = max(r["category_id"] for r in rows)
    without_top = tmp_path / "one" / "without_top.json"
    without_top.write_text(json.dumps([r for r in rows if r["category_id"] != top]))
    no_masks = [{k: v for k, v in p.items() if k != "segmentation"} for p in preds]
    for i, (f, extra, want) in enumerate([
            (pose1, ["--seg", str(seg1)], preds), (pose1, ["--seg", str(seg1), "--index-base", "1"], preds),
            (without_top, [], [p for p in no_masks if p["category_id"] != top])]):
        out1 = tmp_path / f"preds1-{i}.json"
        r = CliRunner().invoke(cli, ["convert", "ultralytics", str(f), "--names", str(yolo / "data.yaml"),
                                     "--data", str(part_root / "test"), "-o", str(out1), *extra])
        assert r.exit_code == 0, r.output
        assert json.loads(out1.read_text()) == want, (f, extra)


def test_what_cannot_be_converted_gets_one_line(part_root, yolo, tmp_path):
    pose, _ = _ultralytics_files(part_root, tmp_path)
    rows = json.loads(pose.read_text())
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("names:\n  0: banana\n  1: teapot\n")
    shifted = tmp_path / "shifted.json"  # ids from 1 where the file uses 0..n-1 and n as well
    shifted.write_text(json.dumps(rows + [{**rows[0], "category_id": 8}]))
    stranger = tmp_path / "stranger.json"
    stranger.write_text(json.dumps([{**rows[0], "image_id": 7}]))
    cases = [
        ([str(pose), "--names", str(bad_yaml)], "'teapot' is not a category"),
        ([str(shifted), "--names", str(yolo / "data.yaml")], "more than the 8 classes"),
        ([str(stranger), "--names", str(yolo / "data.yaml")], "image_id 7 is not an image"),
        ([str(pose), "--names", str(yolo / "data.yaml"), "--index-base", "1"], "is not a class index from 1"),
        (["--names", str(yolo / "data.yaml")], "give a pose predictions.json"),
    ]
    for argv, words in cases:
        r = CliRunner().invoke(cli, ["convert", "ultralytics", *argv, "--data", str(part_root / "test"),
                                     "-o", str(tmp_path / "x.json")])
        assert r.exit_code == 2 and words in r.output and "Traceback" not in r.output, (argv, r.output)
    assert not (tmp_path / "x.json").exists()
