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
from itertools import chain
from pathlib import Path

import numpy as np

from graspme_bench.errors import GraspmeError
from graspme_bench.score.region import BOUND_SIDES, keypoint_bound
from graspme_bench.score.rle import counts_ok

DEFAULT_MAX_MB = 512
MAX_DETECTIONS_PER_IMAGE = 100
WRAPPER_KEYS = {"split", "subset", "seed", "predictions"}


class PredictionsError(GraspmeError):
    pass


@dataclass
class Predictions:
    records: list[dict]  # validated, at most 100 per image, in canonical order (canonical_order)
    sha256: str
    split: str | None = None
    subset: str | None = None
    seed: int | None = None
    warnings: list[str] = field(default_factory=list)


def _reject_constant(name: str):
    raise PredictionsError(f"not valid JSON: {name} is not a number JSON allows")


def _no_duplicates(pairs: list):
    out = dict(pairs)
    if len(out) != len(pairs):  # rare: find the key to name it
        seen = set()
        k = next(k for k, _ in pairs if k in seen or seen.add(k))
        raise PredictionsError(f"not valid JSON: duplicate key {k!r} in an object")
    return out


def read_json(path: Path, max_mb: float = DEFAULT_MAX_MB) -> tuple[object, str]:
    """Parse a predictions file; returns the value and the file's SHA-256."""
    try:
        size = path.stat().st_size
    except OSError as e:
        raise PredictionsError(f"cannot read {path}: {e.strerror}") from None
    if size > max_mb * 1024 * 1024:
        raise PredictionsError(f"{path} is {size / 2**20:.0f} MB, more than the limit of {max_mb:g} MB "
                               f"(raise the size limit)")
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


_NUMBER_TYPES = {int, float}
_FLOAT_MAX = 1.7976931348623157e308  # an int beyond it overflows a float; inf is beyond it


def _num(v) -> bool:
    try:
        return type(v) in _NUMBER_TYPES and math.isfinite(v)
    except OverflowError:  # an integer beyond any float
        return False


def _finite(values) -> bool:
    try:
        return bool(np.isfinite(np.asarray(values, dtype=np.float64)).all())
    except OverflowError:
        return False


def float_rows(rows: list[list]) -> np.ndarray:
    """Equal-length lists of numbers as a float64 array [len(rows), length]: flattened first,
    which numpy converts 3 to 5 times faster than the nested lists (100,000 keypoint lists a
    file, converted by several metrics)."""
    return np.array(list(chain.from_iterable(rows)), dtype=np.float64).reshape(len(rows), -1)


def _numbers(values: list) -> bool:
    """All plain ints or floats (not bools, strings, ...), all finite."""
    return set(map(type, values)) <= _NUMBER_TYPES and _finite(values)


def _int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def unwrap(value) -> tuple[list, dict]:
    """The predictions list and the wrapper's fields (split, subset, seed)."""
    if isinstance(value, list):
        return value, {}
    if not isinstance(value, dict):
        raise PredictionsError("top level must be a list of predictions or an object with "
                               "\"predictions\"")
    if value.keys() >= {"images", "annotations", "categories"}:
        raise PredictionsError("this is a COCO ground-truth file (images, annotations, "
                               "categories), not predictions: score takes a COCO results list "
                               "[{image_id, category_id, score, ...}] or {\"predictions\": [...]}")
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


def image_side(image: dict) -> float:
    """The image's larger side (pixels): a keypoint coordinate must lie within
    region.keypoint_bound of it, so that every distance and region of a prediction stays finite
    (metric 1.4; 1.3 moved such coordinates onto the bound for the regions only, and a keypoint
    at 1e200 made mDist infinite)."""
    return float(max(image["width"], image["height"]))


def _check_bulk(boxes: list, kps: list, rles: list, num_keypoints: int,
                limits: list[float] | None = None) -> None:
    """Boxes, keypoints and compressed RLE counts of all records at once (numpy, and the
    vectorised RLE checker); the first bad record is named. `limits`: each keypoint record's
    image_side."""
    _check_numbers(boxes, 4, "bbox must be 4 finite numbers [x, y, w, h]", "bbox must be 4 finite numbers")
    if boxes:
        wh = float_rows([b for _, b in boxes])[:, 2:]
        bad = np.flatnonzero((wh < 0).any(axis=1))
        if len(bad):
            raise PredictionsError(f"prediction {boxes[bad[0]][0]}: bbox has a negative width or height")
    n = 3 * num_keypoints
    _check_numbers(kps, n, f"keypoints must be a list of {n} numbers (x, y, v for K = {num_keypoints})",
                   "keypoints must be finite numbers")
    if kps and limits is not None:
        _check_keypoint_bound(kps, num_keypoints, limits)
    compressed = [(i, seg) for i, seg in rles if isinstance(seg["counts"], str)]
    if compressed:
        ok = counts_ok([seg["counts"].encode("ascii") for _, seg in compressed],
                       [seg["size"][0] * seg["size"][1] for _, seg in compressed])
        bad = np.flatnonzero(~ok)
        if len(bad):
            raise PredictionsError(f"prediction {compressed[bad[0]][0]}: segmentation: RLE counts "
                                   f"are malformed or do not cover the image")


def _check_keypoint_bound(kps: list, num_keypoints: int, limits: list[float]) -> None:
    xy = float_rows([k for _, k in kps]).reshape(len(kps), num_keypoints, 3)[:, :, :2]
    lo, hi = keypoint_bound(np.asarray(limits, dtype=np.float64)[:, None, None])
    bad = np.argwhere((xy < lo) | (xy > hi))
    if len(bad):
        row, point, axis = (int(v) for v in bad[0])
        value, (low, high) = xy[row, point, axis], keypoint_bound(limits[row])
        raise PredictionsError(f"prediction {kps[row][0]}: keypoints: keypoint {point + 1}'s {'xy'[axis]} = "
                               f"{value:g} lies more than {BOUND_SIDES} image sides outside the image "
                               f"(allowed: {low:g} to {high:g})")


def _record_head(i: int, r, images: dict[int, dict], category_ids: set[int]) -> dict:
    """Prediction i's image, category and score, checked: its clean record so far."""
    # the common case first, in as few steps as it takes (100,000 records a file)
    if type(r) is dict:
        image_id, category_id, score = r.get("image_id"), r.get("category_id"), r.get("score")
        if (type(image_id) is int and image_id in images and type(category_id) is int
                and category_id in category_ids and type(score) in _NUMBER_TYPES
                and -_FLOAT_MAX <= score <= _FLOAT_MAX):
            return {"image_id": image_id, "category_id": category_id, "score": float(score), "_index": i}
    if type(r) is not dict:
        raise PredictionsError(f"prediction {i}: must be an object")
    try:
        image_id, category_id, score = r["image_id"], r["category_id"], r["score"]
    except KeyError:
        missing = next(k for k in ("image_id", "category_id", "score") if k not in r)
        raise PredictionsError(f"prediction {i}: missing field {missing!r}") from None
    if type(image_id) is not int:
        raise PredictionsError(f"prediction {i}: image_id must be an integer")
    if image_id not in images:
        raise PredictionsError(f"prediction {i}: image_id {image_id} is not an image of this subset")
    if type(category_id) is not int:
        raise PredictionsError(f"prediction {i}: category_id must be an integer")
    if category_id not in category_ids:
        raise PredictionsError(f"prediction {i}: unknown category_id {category_id} (known: "
                               f"{', '.join(map(str, sorted(category_ids)))})")
    if not _num(score):
        raise PredictionsError(f"prediction {i}: score must be a finite number")
    return {"image_id": image_id, "category_id": category_id, "score": float(score), "_index": i}


def validate_records(raw: list, images: dict[int, dict], category_ids: set[int],
                     num_keypoints: int) -> tuple[list[dict], list[str]]:
    """Check every record against the ground truth's images, categories and K.
    Returns the clean records (at most 100 per image) and warnings. The per-record checks are
    plain Python; keypoints, boxes and masks are then checked in bulk (with a slow path that
    only runs to name the first bad record)."""
    clean: list[dict] = []
    boxes: list[tuple[int, list]] = []  # (record index, bbox)
    kps: list[tuple[int, list]] = []
    rles: list[tuple[int, dict]] = []
    limits: list[float] = []  # each keypoint record's image's larger side
    for i, r in enumerate(raw):
        rec = _record_head(i, r, images, category_ids)
        if "bbox" in r:
            rec["bbox"] = r["bbox"]
            boxes.append((i, r["bbox"]))
        if "segmentation" in r:
            rec["segmentation"] = _check_rle(r["segmentation"], images[rec["image_id"]], f"prediction {i}")
            rles.append((i, rec["segmentation"]))
        if "keypoints" in r:
            rec["keypoints"] = r["keypoints"]
            kps.append((i, r["keypoints"]))
            limits.append(image_side(images[rec["image_id"]]))
        if len(rec) == 4:
            raise PredictionsError(f"prediction {i}: needs at least one of bbox, segmentation, keypoints")
        clean.append(rec)
    _check_bulk(boxes, kps, rles, num_keypoints, limits)
    return _top_per_image(canonical_order(clean))


def _content(r: dict) -> str:
    """A record's scored fields but its category as canonical text (numbers as floats): what
    orders equal scores."""
    return repr(([float(v) for v in r.get("bbox", ())], [float(v) for v in r.get("keypoints", ())],
                 r.get("segmentation", {}).get("counts", "")))


def canonical_order(records: list[dict]) -> list[dict]:
    """The records by image, then score (highest first), then, among equal scores of an image,
    by their content (box, keypoints, mask as canonical text), then by category; `_index`
    renumbered in that order. Every metric reads detections in order of score, and COCO breaks
    equal scores by the records' order: sorted so, a file's order cannot move a figure (the
    oracle and the random baseline give every record the score 1). The category comes last so
    that relabelling cannot reorder records that differ in anything else: the class-agnostic
    figures, which ignore the label, then never read it, not even through the order or the cap
    of 100 an image (records that differ only in their label are alike to them)."""
    ties: dict[tuple[int, float], int] = {}
    for r in records:
        k = (r["image_id"], r["score"])
        ties[k] = ties.get(k, 0) + 1
    out = sorted(records, key=lambda r: (r["image_id"], -r["score"],
                                         (_content(r), r["category_id"])
                                         if ties[r["image_id"], r["score"]] > 1 else ("", 0)))
    for n, r in enumerate(out):
        r["_index"] = n
    return out


def _check_numbers(items: list[tuple[int, list]], length: int, shape_msg: str, value_msg: str) -> None:
    """Every item a list of `length` plain, finite ints or floats; else name the first bad one."""
    if not items:
        return
    if not all(type(v) is list and len(v) == length for _, v in items):
        i = next(i for i, v in items if type(v) is not list or len(v) != length)
        raise PredictionsError(f"prediction {i}: {shape_msg}")
    flat = list(chain.from_iterable(v for _, v in items))
    if not set(map(type, flat)) <= _NUMBER_TYPES or not _finite(flat):
        i = next(i for i, v in items if not _numbers(v))
        raise PredictionsError(f"prediction {i}: {value_msg}")


def _check_rle(seg, image: dict, where: str) -> dict:
    # the common case first, in as few steps as it takes (100,000 masks a file)
    if type(seg) is dict and len(seg) == 2:
        size, counts = seg.get("size"), seg.get("counts")
        if (type(size) is list and len(size) == 2 and type(size[0]) is int and type(size[1]) is int
                and size[0] == image["height"] and size[1] == image["width"]
                and type(counts) is str and counts.isascii()):
            return {"size": size, "counts": counts}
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
