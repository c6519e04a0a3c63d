"""A Hugging Face dataset folder: Parquet shards with the image bytes and all labels, one row
per scene, and a dataset card. `datasets.load_dataset(OUT)` loads it as it is (also pandas and
DuckDB read the shards).

OUT/README.md is the card: the Hub's YAML header (configs with one data_files pattern per split,
the features, license, citation, and our provenance under `graspme_bench`), then what the
columns mean. OUT/data/<split>-NNNNN-of-NNNNN.parquet, 500 scenes a shard, the Hub's file names
and split names (our `val` is the Hub's `validation`).

Columns: image_id, file_name, width, height, image / depth / segmentation (Image features: the
PNG bytes, decoded on access; depth is 16 bit), depth_scale, K (9), world_to_camera (16), and
`objects`: a list of (id, category_id, category (a ClassLabel: index = category_id - 1),
segmentation_id, bbox, bbox_amodal, area, segmentation_counts, keypoints, num_keypoints,
keypoints_3d). The Parquet schema's `huggingface` metadata declares the features, so the images
come back decoded and the classes named without a cast.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from graspme_bench.dataset.layout import open_dataset, read_annotations
from graspme_bench.io import write_bytes_atomic

SHARD = 500
HUB_SPLIT = {"train": "train", "val": "validation", "test": "test"}
_LF = pa.list_(pa.float64())
_IMAGE = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
CITATION = """@inproceedings{hager2021graspme,
  title     = {GraspME -- Grasp Manifold Estimator},
  author    = {Hager, Janik and Bauer, Ruben and Toussaint, Marc and Mainprice, Jim},
  booktitle = {IEEE International Conference on Robot and Human Interactive Communication (RO-MAN)},
  year      = {2021}
}"""


def schema(class_names: list[str]) -> pa.Schema:
    obj = pa.struct([("id", pa.int64()), ("category_id", pa.int64()), ("category", pa.int64()),
                     ("segmentation_id", pa.int64()), ("bbox", _LF), ("bbox_amodal", _LF),
                     ("area", pa.int64()), ("segmentation_counts", pa.string()), ("keypoints", _LF),
                     ("num_keypoints", pa.int64()), ("keypoints_3d", _LF)])
    fields = pa.schema([("image_id", pa.int64()), ("file_name", pa.string()), ("width", pa.int64()),
                        ("height", pa.int64()), ("image", _IMAGE), ("depth", _IMAGE),
                        ("segmentation", _IMAGE), ("depth_scale", pa.float64()), ("K", _LF),
                        ("world_to_camera", _LF), ("objects", pa.list_(obj))])
    hf = {"info": {"features": features(class_names)}}
    return fields.with_metadata({b"huggingface": json.dumps(hf).encode()})


def features(class_names: list[str]) -> dict:
    """The `datasets` Features of a row, as Features.to_dict() writes them (datasets >= 4)."""
    value = lambda t: {"dtype": t, "_type": "Value"}  # noqa: E731
    floats = {"feature": value("float64"), "_type": "List"}
    image = {"_type": "Image"}
    obj = {"id": value("int64"), "category_id": value("int64"),
           "category": {"names": list(class_names), "_type": "ClassLabel"},
           "segmentation_id": value("int64"), "bbox": floats, "bbox_amodal": floats, "area": value("int64"),
           "segmentation_counts": value("string"), "keypoints": floats, "num_keypoints": value("int64"),
           "keypoints_3d": floats}
    return {"image_id": value("int64"), "file_name": value("string"), "width": value("int64"),
            "height": value("int64"), "image": image, "depth": image, "segmentation": image,
            "depth_scale": value("float64"), "K": floats, "world_to_camera": floats,
            "objects": {"feature": obj, "_type": "List"}}


def _row(sdir: Path, im: dict, anns: list[dict]) -> dict:
    def img(key):
        name = im[key]
        return {"bytes": (sdir / name).read_bytes(), "path": name}

    return {"image_id": im["id"], "file_name": im["file_name"], "width": im["width"], "height": im["height"],
            "image": img("file_name"), "depth": img("depth_file"), "segmentation": img("segmentation_file"),
            "depth_scale": im["depth_scale"], "K": sum(im["K"], []),
            "world_to_camera": sum(im["world_to_camera"], []),
            "objects": [{"id": a["id"], "category_id": a["category_id"], "category": a["category_id"] - 1,
                         "segmentation_id": a["segmentation_id"], "bbox": a["bbox"],
                         "bbox_amodal": a["bbox_amodal"], "area": a["area"],
                         "segmentation_counts": a["segmentation"]["counts"],
                         "keypoints": [float(v) for v in a["keypoints"]], "num_keypoints": a["num_keypoints"],
                         "keypoints_3d": a["keypoints_3d"]} for a in anns]}


def export_parquet(data: Path, out: Path) -> list[Path]:
    view = open_dataset(data)
    data, out, meta = view.root, Path(out), view.meta
    written, cats, counts, sizes = [], None, {}, {}
    for subset in view.subsets:
        sdir = data / subset
        coco = read_annotations(sdir)
        cats = coco["categories"]
        sch = schema([c["name"] for c in cats])
        by_image: dict[int, list] = {}
        for a in coco["annotations"]:
            by_image.setdefault(a["image_id"], []).append(a)
        images = coco["images"]
        n = max(1, -(-len(images) // SHARD))
        counts[subset] = len(images)
        sizes[subset] = [0, 0]  # the Arrow data's bytes (the Hub's num_bytes), the files' bytes
        for i, s in enumerate(range(0, max(len(images), 1), SHARD)):
            rows = [_row(sdir, im, by_image.get(im["id"], [])) for im in images[s:s + SHARD]]
            buf = io.BytesIO()
            table = pa.Table.from_pylist(rows, schema=sch)
            pq.write_table(table, buf, compression="zstd")
            sizes[subset][0] += table.nbytes
            sizes[subset][1] += buf.tell()
            path = out / "data" / f"{HUB_SPLIT[subset]}-{i:05d}-of-{n:05d}.parquet"
            write_bytes_atomic(path, buf.getvalue())
            written.append(path)
    write_bytes_atomic(out / "README.md", card(meta, cats or [], counts, sizes).encode())
    return written


def card(meta: dict, categories: list[dict], counts: dict[str, int],
         sizes: dict[str, list[int]] | None = None) -> str:
    """The dataset card: the Hub's YAML header (with each split's num_bytes, the Arrow data's
    size, which `datasets` requires of a well-formed `splits` list), then what the columns mean."""
    sizes = sizes or {}
    names = [c["name"] for c in categories]
    splits = [s for s in ("train", "val", "test") if s in counts]
    k = len(categories[0]["keypoints"]) if categories else 0
    y = ["---", "license: mit", "pretty_name: graspme-bench " + str(meta.get("split")),
         "task_categories:", "- keypoint-detection", "- object-detection", "- image-segmentation",
         "tags:", "- robotics", "- grasping", "- synthetic", "configs:", "- config_name: default",
         "  data_files:"]
    for s in splits:
        y += [f"  - split: {HUB_SPLIT[s]}", f"    path: data/{HUB_SPLIT[s]}-*.parquet"]
    y += ["dataset_info:", "  features:"]
    y += _yaml_features(features(names), 2)
    y.append("  splits:")
    for s in splits:
        y += [f"  - name: {HUB_SPLIT[s]}", f"    num_bytes: {sizes.get(s, [0, 0])[0]}",
              f"    num_examples: {counts[s]}"]
    y += [f"  download_size: {sum(v[1] for v in sizes.values())}",
          f"  dataset_size: {sum(v[0] for v in sizes.values())}"]
    y += ["graspme_bench:"]
    for key in ("benchmark_version", "split", "seed", "image_size", "renderer", "num_keypoints", "oks_sigma",
                "split_spec_sha256", "package_version", "pybullet_version"):
        y.append(f"  {key}: {json.dumps(meta.get(key))}")
    y += ["  keypoints:"] + [f"    {c['name']}: {json.dumps(c['keypoints'])}" for c in categories]
    y += ["---", ""]
    title = f"{meta.get('split')} split (seed {meta.get('seed')}, benchmark {meta.get('benchmark_version')})"
    body = f"""# graspme-bench: {title}

Synthetic table-top scenes for grasp manifold estimation, made by `graspme-bench generate
--split {meta.get('split')} --seed {meta.get('seed')}`: RGB images with depth, instance
segmentation, boxes, masks and K = {k} grasp-manifold keypoints per object (GraspME, Hager et
al., RO-MAN 2021). Splits here: {', '.join(f'{HUB_SPLIT[s]} ({counts[s]} scenes)' for s in splits)}.
Score predictions with `graspme-bench score` (COCO AP with keypoint sigma {meta.get('oks_sigma')},
grasp-manifold IoU, keypoint distances).

## Columns (one row per scene)

- `image`, `depth`, `segmentation`: images, decoded on access. `depth` is 16 bit: value x
  `depth_scale` = millimetres along the optical axis; `segmentation` holds each object's
  `segmentation_id` (0 = table or background).
- `K` (3 x 3, row-major) and `world_to_camera` (4 x 4, OpenCV frame): pixel = K @ X_cam / z in
  COCO's continuous coordinates (pixel (col, row) covers [col, col + 1) x [row, row + 1)).
- `objects`: per visible object `category` (class names: {', '.join(names)}), `category_id`
  (= category + 1, the COCO id), `bbox` [x, y, w, h] of the visible mask, `bbox_amodal` (the
  projected mesh), `area`, `segmentation_counts` (COCO RLE counts of the visible mask, size
  [height, width]), `keypoints` [x, y, v] x K (v = 2 visible, 1 hidden or outside the image,
  0 padding), `num_keypoints`, `keypoints_3d` (K x 3, world, metres).

Keypoint names per class are under `graspme_bench.keypoints` in this card's header. The full
format: docs/FORMAT.md of graspme-bench.

## Citation

```bibtex
{CITATION}
```
"""
    return "\n".join(y) + body


def _yaml_features(feats: dict, indent: int) -> list[str]:
    """datasets' `dataset_info.features` YAML for our features (names, dtypes, class labels)."""
    pad = " " * indent
    out = []
    for name, f in feats.items():
        out.append(f"{pad}- name: {name}")
        out += _yaml_feature(f, indent + 2)
    return out


def _yaml_feature(f: dict, indent: int) -> list[str]:
    pad = " " * indent
    t = f["_type"]
    if t == "Value":
        return [f"{pad}dtype: {f['dtype']}"]
    if t == "Image":
        return [f"{pad}dtype: image"]
    if t == "ClassLabel":
        return [f"{pad}dtype:", f"{pad}  class_label:", f"{pad}    names:"] + \
               [f"{pad}      '{i}': {n}" for i, n in enumerate(f["names"])]
    inner = f["feature"]  # a List
    if inner.get("_type") == "Value":
        return [f"{pad}list: {inner['dtype']}"]
    out = [f"{pad}list:"]
    for name, sub in inner.items():
        out.append(f"{pad}- name: {name}")
        out += _yaml_feature(sub, indent + 2)
    return out
