"""Parquet shards with the image bytes and all labels, one row per scene: loadable by
Hugging Face `datasets` (the "parquet" builder), pandas and DuckDB.

OUT/<subset>/shard-NNNNN.parquet, 500 scenes a shard. Columns: image_id, file_name, width,
height, image (PNG bytes), depth (16-bit PNG bytes), segmentation (PNG bytes), depth_scale,
K (9), world_to_camera (16), and `objects`: a list of structs (id, category_id, category,
segmentation_id, bbox, bbox_amodal, area, segmentation_counts, keypoints, num_keypoints,
keypoints_3d).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from graspme_bench.errors import GraspmeError
from graspme_bench.io import write_bytes_atomic

SHARD = 500
_LF = pa.list_(pa.float64())
OBJECT = pa.struct([("id", pa.int64()), ("category_id", pa.int64()), ("category", pa.string()),
                    ("segmentation_id", pa.int64()), ("bbox", _LF), ("bbox_amodal", _LF),
                    ("area", pa.int64()), ("segmentation_counts", pa.string()), ("keypoints", _LF),
                    ("num_keypoints", pa.int64()), ("keypoints_3d", _LF)])
SCHEMA = pa.schema([("image_id", pa.int64()), ("file_name", pa.string()), ("width", pa.int64()),
                    ("height", pa.int64()), ("image", pa.binary()), ("depth", pa.binary()),
                    ("segmentation", pa.binary()), ("depth_scale", pa.float64()), ("K", _LF),
                    ("world_to_camera", _LF), ("objects", pa.list_(OBJECT))])


def export_parquet(data: Path, out: Path) -> list[Path]:
    data, out = Path(data), Path(out)
    try:
        meta = json.loads((data / "dataset.json").read_bytes())
    except OSError:
        raise GraspmeError(f"{data} is not a dataset folder (no dataset.json)") from None
    written = []
    for subset in meta["subsets"]:
        sdir = data / subset
        coco = json.loads((sdir / "annotations.json").read_bytes())
        names = {c["id"]: c["name"] for c in coco["categories"]}
        by_image: dict[int, list] = {}
        for a in coco["annotations"]:
            by_image.setdefault(a["image_id"], []).append(a)
        for s in range(0, len(coco["images"]), SHARD):
            rows = []
            for im in coco["images"][s:s + SHARD]:
                rows.append({
                    "image_id": im["id"], "file_name": im["file_name"], "width": im["width"],
                    "height": im["height"], "image": (sdir / im["file_name"]).read_bytes(),
                    "depth": (sdir / im["depth_file"]).read_bytes(),
                    "segmentation": (sdir / im["segmentation_file"]).read_bytes(),
                    "depth_scale": im["depth_scale"], "K": sum(im["K"], []),
                    "world_to_camera": sum(im["world_to_camera"], []),
                    "objects": [{"id": a["id"], "category_id": a["category_id"],
                                 "category": names[a["category_id"]], "segmentation_id": a["segmentation_id"],
                                 "bbox": a["bbox"], "bbox_amodal": a["bbox_amodal"], "area": a["area"],
                                 "segmentation_counts": a["segmentation"]["counts"],
                                 "keypoints": [float(v) for v in a["keypoints"]],
                                 "num_keypoints": a["num_keypoints"], "keypoints_3d": a["keypoints_3d"]}
                                for a in by_image.get(im["id"], [])]})
            buf = io.BytesIO()
            table = pa.Table.from_pylist(rows, schema=SCHEMA).replace_schema_metadata(
                {b"graspme_bench": json.dumps({k: meta[k] for k in ("split", "seed", "image_size")}
                                              | {"subset": subset}).encode()})
            pq.write_table(table, buf, compression="zstd")
            path = out / subset / f"shard-{s // SHARD:05d}.parquet"
            write_bytes_atomic(path, buf.getvalue())
            written.append(path)
    return written
