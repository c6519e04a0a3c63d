"""Grasps from any grasp planner, as `grasp-eval` takes them beside manifold predictions
(docs/GRASPING.md, "Any grasp planner"). Four formats, each a JSON object
{"format": ..., "grasps": [...]}:

- `rectangles` (planar grasps in the image, Jacquard's five numbers): image_id, center [x, y]
  (pixels, COCO's continuous coordinates: the image spans 0..W), angle (degrees: the direction
  the fingers close along, from the image's +x axis towards +y, i.e. clockwise as the image is
  shown; 0 and 180 are the same grasp), opening (pixels between the fingers), jaw (pixels: the
  fingers' size across the opening), score.
- `cornell` (Cornell's four corners, read as ggcnn's `GraspRectangles.load_from_cornell_file`
  and `GraspRectangle` read them): image_id, corners [[x, y] x 4] (pixels), score. p0 -> p1 is
  the closing direction and |p0 p1| the opening, |p1 p2| the jaw, the centre the corners' mean;
  a rectangle like any other from there.
- `poses` (6-DoF gripper poses in the camera frame, GraspNet-1Billion's convention): image_id,
  translation [x, y, z] (metres, the camera frame of the image's world_to_camera: x right, y down,
  z forward, OpenCV's), rotation [[3], [3], [3]] (rows of the matrix whose columns are the
  approach direction, the closing direction and their cross product), width (metres between the
  fingers), score, and optionally depth (metres, graspnetAPI's: the fingertips reach `depth`
  beyond the translation along the approach; absent: 0.01, the gripper's own tip_beyond).
- `graspnet` (graspnetAPI's `GraspGroup` rows as they are laid out): image_id, array (17 numbers:
  score, width, height, depth, rotation 9 row-major, translation 3, object id); read as a pose
  with that depth (height and object id are not used: the object is the one under the grasp).

Checked as untrusted input: a malformed grasp (a missing or unknown field, a value of the wrong
type, a matrix that is not a rotation) is named in one line with its index and refuses the file;
a well-formed grasp the gripper cannot execute (wider than the stroke, fingertips beyond the
fingers' length, behind the camera) fails as that one grasp, counted by reason in the report."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspme_bench.errors import GraspmeError

FORMATS = ("rectangles", "cornell", "poses", "graspnet")
KIND_OF = {"rectangles": "rectangles", "cornell": "rectangles", "poses": "poses", "graspnet": "poses"}
MAX_GRASPS_PER_IMAGE = 100
ROTATION_TOLERANCE = 1e-3  # |R^T R - I| and |det R - 1| beyond this: not a rotation
FIELDS = {"rectangles": ("image_id", "center", "angle", "opening", "jaw", "score"),
          "cornell": ("image_id", "corners", "score"),
          "poses": ("image_id", "translation", "rotation", "width", "score"),
          "graspnet": ("image_id", "array")}
OPTIONAL = {"poses": ("depth",)}
GRASPNET_ROW = 17


@dataclass(frozen=True)
class PlannedGrasp:
    index: int  # in the file
    image_id: int
    score: float
    kind: str  # rectangles or poses
    uv: tuple[float, float]  # rectangles: the centre; poses: the translation's projection (later)
    direction: tuple[float, float] | None = None  # rectangles: the jaw axis in the image (unit)
    opening_px: float | None = None
    translation: tuple[float, float, float] | None = None  # poses, camera frame (m)
    rotation: tuple[tuple[float, ...], ...] | None = None  # poses: rows, columns approach, closing, cross
    width_m: float | None = None
    depth_m: float | None = None  # poses: the fingertips' reach beyond the translation (graspnetAPI's)
    impossible: str | None = None  # why the gripper cannot execute it (it fails as one grasp)


def is_grasp_file(value) -> bool:
    return isinstance(value, dict) and "format" in value and "grasps" in value


def _finite(v) -> bool:
    return type(v) in (int, float) and math.isfinite(v)


def _vector(v, n: int) -> bool:
    return isinstance(v, list) and len(v) == n and all(_finite(x) for x in v)


def _bad(i: int, text: str) -> GraspmeError:
    return GraspmeError(f"grasp {i}: {text}")


def _rectangle(i: int, g: dict, image_id: int, score: float) -> PlannedGrasp:
    if not _vector(g["center"], 2):
        raise _bad(i, "center must be [x, y], two finite numbers (pixels)")
    for key in ("angle", "opening", "jaw"):
        if not _finite(g[key]):
            raise _bad(i, f"{key} must be a finite number")
    if g["opening"] <= 0 or g["jaw"] <= 0:
        raise _bad(i, "opening and jaw must be positive (pixels)")
    a = math.radians(g["angle"])
    closing = (math.cos(a), math.sin(a))
    return PlannedGrasp(i, image_id, score, "rectangles", (float(g["center"][0]), float(g["center"][1])),
                        (-closing[1], closing[0]), float(g["opening"]))


def _cornell(i: int, g: dict, image_id: int, score: float) -> PlannedGrasp:
    c = g["corners"]
    if not (isinstance(c, list) and len(c) == 4 and all(_vector(p, 2) for p in c)):
        raise _bad(i, "corners must be four [x, y] points of finite numbers (pixels)")
    p = np.asarray(c, dtype=float)
    closing, jaw_edge = p[1] - p[0], p[2] - p[1]
    opening, jaw = float(np.hypot(*closing)), float(np.hypot(*jaw_edge))
    if opening <= 0 or jaw <= 0:
        raise _bad(i, "corners: p0 -> p1 (the opening) and p1 -> p2 (the jaw) must have a length")
    d = closing / opening
    centre = p.mean(axis=0)
    return PlannedGrasp(i, image_id, score, "rectangles", (float(centre[0]), float(centre[1])),
                        (float(-d[1]), float(d[0])), opening)


def _graspnet(i: int, g: dict, image_id: int, stroke: float, finger: float) -> PlannedGrasp:
    a = g["array"]
    if not (isinstance(a, list) and len(a) == GRASPNET_ROW and all(_finite(x) for x in a)):
        raise _bad(i, f"array must be graspnetAPI's {GRASPNET_ROW} numbers (score, width, height, depth, "
                      f"rotation 9 row-major, translation 3, object id)")
    pose = {"translation": list(a[13:16]), "rotation": [list(a[4:7]), list(a[7:10]), list(a[10:13])],
            "width": a[1], "depth": a[3]}
    return _pose(i, pose, image_id, float(a[0]), stroke, finger)


def _pose(i: int, g: dict, image_id: int, score: float, stroke: float, finger: float) -> PlannedGrasp:
    if not _vector(g["translation"], 3):
        raise _bad(i, "translation must be [x, y, z], three finite numbers (metres)")
    r = g["rotation"]
    if not (isinstance(r, list) and len(r) == 3 and all(_vector(row, 3) for row in r)):
        raise _bad(i, "rotation must be a 3 x 3 matrix of finite numbers (three rows of three)")
    R = np.asarray(r, dtype=float)
    off = float(np.abs(R.T @ R - np.eye(3)).max())
    if off > ROTATION_TOLERANCE or abs(np.linalg.det(R) - 1) > ROTATION_TOLERANCE:
        raise _bad(i, f"rotation is not a rotation (R^T R differs from I by {off:.3g}, "
                      f"det {np.linalg.det(R):.3g})")
    if not _finite(g["width"]) or g["width"] <= 0:
        raise _bad(i, "width must be a positive finite number (metres)")
    depth = g.get("depth")
    if depth is not None and not _finite(depth):
        raise _bad(i, "depth must be a finite number (metres)")
    impossible = None
    if g["width"] > stroke + 1e-9:
        impossible = "wider than the stroke"
    elif depth is not None and not 0 <= depth <= finger:
        impossible = "depth beyond the fingers"
    elif g["translation"][2] <= 0:
        impossible = "behind the camera"
    return PlannedGrasp(i, image_id, score, "poses", (0.0, 0.0),
                        translation=tuple(map(float, g["translation"])),
                        rotation=tuple(tuple(map(float, row)) for row in r), width_m=float(g["width"]),
                        depth_m=None if depth is None else float(depth), impossible=impossible)


def _check_fields(i: int, g, kind: str) -> None:
    if not isinstance(g, dict):
        raise _bad(i, "must be an object")
    fields, optional = FIELDS[kind], OPTIONAL.get(kind, ())
    missing = [f for f in fields if f not in g]
    if missing:
        raise _bad(i, f"missing field {missing[0]!r} ({kind}: {', '.join(fields)})")
    extra = sorted(set(g) - set(fields) - set(optional))
    if extra:
        raise _bad(i, f"unknown field {extra[0]!r} ({kind}: {', '.join(fields + optional)})")


def read_grasps(value: dict, images: dict[int, dict], subset_dir: Path, stroke: float,
                finger: float = 0.05) -> tuple[str, list[PlannedGrasp]]:
    """The format and the checked grasps of a parsed grasp file (`finger`: the fingers' length,
    the deepest a pose's fingertips can reach past its translation)."""
    kind = value.get("format")
    if kind not in FORMATS:
        raise GraspmeError(f"format {kind!r} is not one of {', '.join(FORMATS)} (docs/GRASPING.md)")
    unknown = set(value) - {"format", "grasps"}
    if unknown:
        raise GraspmeError(f"top level: unknown field {sorted(unknown)[0]!r} (allowed: format, grasps)")
    if not isinstance(value["grasps"], list):
        raise GraspmeError("\"grasps\" must be a list")
    out, per_image = [], {}
    for i, g in enumerate(value["grasps"]):
        _check_fields(i, g, kind)
        image_id = g["image_id"]
        if type(image_id) is not int or image_id not in images:
            raise _bad(i, f"image_id {image_id!r} is not an image of {subset_dir} (a grasps file for other "
                          f"scenes?)")
        if "score" in g and not _finite(g["score"]):
            raise _bad(i, "score must be a finite number")
        per_image[image_id] = per_image.get(image_id, 0) + 1
        if per_image[image_id] > MAX_GRASPS_PER_IMAGE:
            raise _bad(i, f"more than {MAX_GRASPS_PER_IMAGE} grasps for image {image_id}")
        score = float(g.get("score", 0.0))
        if kind == "rectangles":
            out.append(_rectangle(i, g, image_id, score))
        elif kind == "cornell":
            out.append(_cornell(i, g, image_id, score))
        elif kind == "poses":
            out.append(_pose(i, g, image_id, score, stroke, finger))
        else:
            out.append(_graspnet(i, g, image_id, stroke, finger))
    return kind, out
