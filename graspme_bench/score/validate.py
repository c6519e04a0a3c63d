"""Reading a predictions file: untrusted input, checked field by field.

Every defect is refused with one line that names the record index and the field. Nothing
from the file is executed: plain JSON only (no NaN or Infinity literals, no duplicate keys),
bounded in size and nesting.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from graspme_bench.errors import GraspmeError
from graspme_bench.score.rle import counts_ok

DEFAULT_MAX_MB = 512
MAX_DETECTIONS_PER_IMAGE = 100
WRAPPER_KEYS = {"split", "subset", "seed", "predictions"}


class PredictionsError(GraspmeError):
    pass


@dataclass
class Predictions:
    records: list[dict]  # validated, at most 100 per image, in file order
    sha256: str
    split: str | None = None
    subset: str | None = None
    seed: int | None = None
    warnings: list[str] = field(default_factory=list)


def _reject_constant(name: str):
    raise PredictionsError(f"not valid JSON: {name} is not a number JSON allows")


def _no_duplicates(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise PredictionsError(f"not valid JSON: duplicate key {k!r} in an object")
        out[k] = v
    return out


def read_json(path: Path, max_mb: float = DEFAULT_MAX_MB) -> tuple[object, str]:
    """Parse a predictions file; returns the value and the file's SHA-256."""
    try:
        size = path.stat().st_size
    except OSError as e:
        raise PredictionsError(f"cannot read {path}: {e.strerror}") from None
    if size > max_mb * 1024 * 1024:
        raise PredictionsError(f"{path} is {size / 2**20:.0f} MB, more than the limit of {max_mb:g} MB "
                               f"(raise it with --max-size-mb)")
    data = path.read_bytes()
    if not data.strip():
        raise PredictionsError(f"{path} is empty")
    try:
        value = json.loads(data, parse_constant=_reject_constant, object_pairs_hook=_no_duplicates)
    except RecursionError:
        raise PredictionsError("not valid JSON: nested too deeply") from None
    except (UnicodeDecodeError, ValueError) as e:
        if isinstance(e, PredictionsError):
            raise
        raise PredictionsError(f"not valid JSON: {e}") from None
    return value, hashlib.sha256(data).hexdigest()


def _num(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def unwrap(value) -> tuple[list, dict]:
    """The predictions list and the wrapper's fields (split, subset, seed)."""
    if isinstance(value, list):
        return value, {}
    if not isinstance(value, dict):
        raise PredictionsError("top level must be a list of predictions or an object with "
                               "\"predictions\"")
    unknown = set(value) - WRAPPER_KEYS
    if unknown:
        raise PredictionsError(f"top level: unknown field {sorted(unknown)[0]!r} (allowed: "
                               f"{', '.join(sorted(WRAPPER_KEYS))})")
    if "predictions" not in value or not isinstance(value["predictions"], list):
        raise PredictionsError("top level: \"predictions\" must be a list")
    meta = {}
    for key in ("split", "subset"):
        if key in value:
            if not isinstance(value[key], str) or not value[key]:
                raise PredictionsError(f"top level: {key} must be a string")
            meta[key] = value[key]
    if "seed" in value:
        if not _int(value["seed"]) or value["seed"] < 0:
            raise PredictionsError("top level: seed must be an integer >= 0")
        meta["seed"] = value["seed"]
    return value["predictions"], meta


def validate_records(raw: list, images: dict[int, dict], category_ids: set[int],
                     num_keypoints: int) -> tuple[list[dict], list[str]]:
    """Check every record against the ground truth's images, categories and K.
    Returns the clean records (at most 100 per image) and warnings."""
    clean: list[dict] = []
    rle_checks: list[tuple[int, bytes, int]] = []
    for i, r in enumerate(raw):
        where = f"prediction {i}"
        if not isinstance(r, dict):
            raise PredictionsError(f"{where}: must be an object")
        for key in ("image_id", "category_id", "score"):
            if key not in r:
                raise PredictionsError(f"{where}: missing field {key!r}")
        if not _int(r["image_id"]):
            raise PredictionsError(f"{where}: image_id must be an integer")
        if r["image_id"] not in images:
            raise PredictionsError(f"{where}: image_id {r['image_id']} is not an image of this subset")
        if not _int(r["category_id"]):
            raise PredictionsError(f"{where}: category_id must be an integer")
        if r["category_id"] not in category_ids:
            raise PredictionsError(f"{where}: unknown category_id {r['category_id']} (known: "
                                   f"{', '.join(map(str, sorted(category_ids)))})")
        if not _num(r["score"]):
            raise PredictionsError(f"{where}: score must be a finite number")
        rec = {"image_id": r["image_id"], "category_id": r["category_id"], "score": float(r["score"]),
               "_index": i}
        if "bbox" in r:
            b = r["bbox"]
            if not isinstance(b, list) or len(b) != 4 or not all(_num(x) for x in b):
                raise PredictionsError(f"{where}: bbox must be 4 finite numbers [x, y, w, h]")
            if b[2] < 0 or b[3] < 0:
                raise PredictionsError(f"{where}: bbox has a negative width or height")
            rec["bbox"] = [float(x) for x in b]
        if "segmentation" in r:
            rec["segmentation"] = _check_rle(r["segmentation"], images[r["image_id"]], where)
            counts = rec["segmentation"]["counts"]
            if isinstance(counts, str):
                rle_checks.append((i, counts.encode("ascii"), len(clean)))
        if "keypoints" in r:
            k = r["keypoints"]
            if not isinstance(k, list) or len(k) != 3 * num_keypoints:
                raise PredictionsError(f"{where}: keypoints must be a list of {3 * num_keypoints} "
                                       f"numbers (x, y, v for K = {num_keypoints})")
            if not all(_num(x) for x in k):
                raise PredictionsError(f"{where}: keypoints must be finite numbers")
            rec["keypoints"] = [float(x) for x in k]
        if not ({"bbox", "segmentation", "keypoints"} & set(rec)):
            raise PredictionsError(f"{where}: needs at least one of bbox, segmentation, keypoints")
        clean.append(rec)
    if rle_checks:
        ok = counts_ok([s for _, s, _ in rle_checks],
                       [int(np.prod(clean[j]["segmentation"]["size"])) for _, _, j in rle_checks])
        bad = np.flatnonzero(~ok)
        if len(bad):
            raise PredictionsError(f"prediction {rle_checks[bad[0]][0]}: segmentation: RLE counts "
                                   f"are malformed or do not cover the image")
    return _top_per_image(clean)


def _check_rle(seg, image: dict, where: str) -> dict:
    if not isinstance(seg, dict) or set(seg) != {"size", "counts"}:
        raise PredictionsError(f"{where}: segmentation must be an RLE object {{\"size\": [h, w], "
                               f"\"counts\": ...}} (polygons are not accepted)")
    size = seg["size"]
    if not isinstance(size, list) or len(size) != 2 or not all(_int(s) for s in size):
        raise PredictionsError(f"{where}: segmentation: size must be [height, width]")
    if size != [image["height"], image["width"]]:
        raise PredictionsError(f"{where}: segmentation: size {size} is not the image's "
                               f"[{image['height']}, {image['width']}]")
    counts = seg["counts"]
    if isinstance(counts, str):
        if not counts.isascii():
            raise PredictionsError(f"{where}: segmentation: counts must be ASCII")
        return {"size": size, "counts": counts}
    if isinstance(counts, list):  # uncompressed RLE
        if not all(_int(c) and c >= 0 for c in counts):
            raise PredictionsError(f"{where}: segmentation: counts must be non-negative integers")
        if sum(counts) != size[0] * size[1]:
            raise PredictionsError(f"{where}: segmentation: counts do not cover the image")
        from pycocotools import mask as mask_utils

        rle = mask_utils.frPyObjects({"size": size, "counts": counts}, size[0], size[1])
        return {"size": size, "counts": rle["counts"].decode("ascii")}
    raise PredictionsError(f"{where}: segmentation: counts must be a string or a list of integers")


def _top_per_image(records: list[dict]) -> tuple[list[dict], list[str]]:
    by_image: dict[int, list[dict]] = {}
    for r in records:
        by_image.setdefault(r["image_id"], []).append(r)
    over = [k for k, v in by_image.items() if len(v) > MAX_DETECTIONS_PER_IMAGE]
    if not over:
        return records, []
    keep = set()
    for v in by_image.values():
        best = sorted(v, key=lambda r: (-r["score"], r["_index"]))[:MAX_DETECTIONS_PER_IMAGE]
        keep.update(r["_index"] for r in best)
    warning = (f"{len(over)} image(s) have more than {MAX_DETECTIONS_PER_IMAGE} predictions "
               f"(e.g. image {over[0]}: {len(by_image[over[0]])}); kept the "
               f"{MAX_DETECTIONS_PER_IMAGE} best of each")
    return [r for r in records if r["_index"] in keep], [warning]
