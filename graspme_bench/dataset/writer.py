"""Writing a subset's merged files (COCO annotations, Parquet index) and dataset.json.

Every file is a pure function of its scenes' records, written atomically, with no timestamps
or host names, so a subset's bytes do not depend on who made which scene when.
"""

from __future__ import annotations

import io
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from graspme_bench.dataset.layout import (
    ANNOTATIONS,
    OBJECTS_INDEX,
    SCENES_INDEX,
    DamagedDataset,
    read_annotations,
    repair_hint,
    scene_index,
)
from graspme_bench.io import dumps, write_bytes_atomic

_F = pa.float64()
_LF = pa.list_(pa.float64())
SCENE_SCHEMA = pa.schema([
    ("index", pa.int64()), ("image_id", pa.int64()), ("seed_path", pa.list_(pa.uint64())),
    ("attempts", pa.int64()), ("settle_steps", pa.int64()), ("K", _LF), ("world_to_camera", _LF),
    ("near", _F), ("far", _F), ("fov_y", _F), ("camera_eye", _LF), ("camera_target", _LF),
    ("light_direction", _LF), ("light_color", _LF), ("light_distance", _F), ("light_ambient", _F),
    ("light_diffuse", _F), ("light_specular", _F), ("shadows", pa.bool_()), ("table_size", _F),
    ("table_rgba", _LF), ("rgb_file", pa.string()), ("depth_file", pa.string()),
    ("segmentation_file", pa.string()), ("rgb_sha256", pa.string()), ("depth_sha256", pa.string()),
    ("segmentation_sha256", pa.string()), ("annotations_sha256", pa.string()),
    ("num_objects", pa.int64()), ("num_annotations", pa.int64()),
])
OBJECT_SCHEMA = pa.schema([
    ("scene_index", pa.int64()), ("object_index", pa.int64()), ("instance_id", pa.int64()),
    ("type", pa.string()), ("category_id", pa.int64()), ("params", pa.string()), ("rgba", _LF),
    ("position", _LF), ("orientation", _LF), ("visible_pixels", pa.int64()),
    ("annotation_id", pa.int64()),
])


def _parquet_bytes(rows: list[dict], schema: pa.Schema, provenance: dict) -> bytes:
    table = pa.Table.from_pylist(rows, schema=schema).replace_schema_metadata(
        {b"graspme_bench": dumps(provenance)})
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd", write_statistics=False)
    return buf.getvalue()


def write_subset(subset_dir: Path, records: list[dict], categories: list[dict], info: dict) -> None:
    """annotations.json, scenes.parquet and objects.parquet of a subset, from its records."""
    records = sorted(records, key=lambda r: r["index"])
    coco = {"info": info, "licenses": [], "categories": categories,
            "images": [r["image"] for r in records],
            "annotations": [a for r in records for a in r["annotations"]]}
    write_bytes_atomic(subset_dir / SCENES_INDEX,
                       _parquet_bytes([r["scene"] for r in records], SCENE_SCHEMA, info))
    write_bytes_atomic(subset_dir / OBJECTS_INDEX,
                       _parquet_bytes([o for r in records for o in r["objects"]], OBJECT_SCHEMA, info))
    write_bytes_atomic(subset_dir / ANNOTATIONS, dumps(coco))


def read_index(subset_dir: Path, name: str = SCENES_INDEX) -> list[dict]:
    """A subset's Parquet index (scenes.parquet or objects.parquet) as rows, checked for the
    columns the writer writes (DamagedDataset, one line, if it cannot be read or lacks one)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(subset_dir) / name
    try:
        table = pq.read_table(path)
    except FileNotFoundError:
        raise DamagedDataset(f"{path} is missing{repair_hint(subset_dir)}") from None
    except (OSError, pa.ArrowException) as e:
        first = (str(e).splitlines() or [type(e).__name__])[0][:100]
        raise DamagedDataset(f"{path} is damaged: not a Parquet file ({first})"
                             f"{repair_hint(subset_dir)}") from None
    schema = SCENE_SCHEMA if name == SCENES_INDEX else OBJECT_SCHEMA
    missing = [c for c in schema.names if c not in table.column_names]
    if missing:
        raise DamagedDataset(f"{path} is damaged: no column {missing[0]!r}{repair_hint(subset_dir)}")
    return table.to_pylist()


def read_subset_records(subset_dir: Path) -> list[dict]:
    """The per-scene records back from a subset's merged files (to extend a subset)."""
    coco = read_annotations(subset_dir)
    scenes = read_index(subset_dir)
    objects = read_index(subset_dir, OBJECTS_INDEX)
    by_image: dict[int, list] = {}
    for a in coco["annotations"]:
        by_image.setdefault(a["image_id"], []).append(a)
    by_scene: dict[int, list] = {}
    for o in objects:
        by_scene.setdefault(o["scene_index"], []).append(o)
    rows = {s["index"]: s for s in scenes}
    out = []
    for im in coco["images"]:
        i = scene_index(im["id"])
        out.append({"index": i, "image": im, "annotations": by_image.get(im["id"], []),
                    "scene": rows[i], "objects": by_scene.get(i, [])})
    return out
