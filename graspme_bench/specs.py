"""Frozen dataclasses for object definitions (object_defs/*.toml) and split specs (splits/*.toml).

Everything about an object type or a split lives in those data files; this module only reads
and validates them. A malformed file is refused with one line that names the file and the field.
The formats are described in docs/OBJECTS.md and docs/FORMAT.md.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from graspme_bench.errors import DefinitionError
from graspme_bench.expr import ExpressionError, evaluate, names_in

Expr = str | float  # a number, or an expression of the shape parameters (see expr.py)

SETS = ("simple", "complex")
MANIFOLDS = ("line", "surface")
SYMMETRIES = ("none", "reversible", "cyclic")
MAX_KEYPOINTS = 10

# Fields each procedural part kind takes: "scalar" an expression, "vec3" three expressions,
# "list" one or more expressions, "profile" a list of [r, z] pairs, "int" a positive integer.
# Shapes are built by graspme_bench.objects.meshes; the units are metres and degrees.
PART_FIELDS: dict[str, dict[str, str]] = {
    "box": {"size": "vec3"},
    "cylinder": {"radius": "scalar", "height": "scalar", "radius_y": "scalar", "segments": "int"},
    "capsule": {"radius": "scalar", "height": "scalar", "segments": "int"},
    "ellipsoid": {"radii": "vec3", "segments": "int"},
    "lathe": {"profile": "profile", "segments": "int"},
    "cup": {"radius": "scalar", "height": "scalar", "wall": "scalar", "bottom": "scalar",
            "segments": "int"},
    "arc_tube": {"bend_radius": "scalar", "angle_from": "scalar", "angle_to": "scalar",
                 "radii": "list", "segments": "int", "sides": "int"},
}
REQUIRED_PART_FIELDS = {
    "box": {"size"},
    "cylinder": {"radius", "height"},
    "capsule": {"radius", "height"},
    "ellipsoid": {"radii"},
    "lathe": {"profile"},
    "cup": {"radius", "height", "wall", "bottom"},
    "arc_tube": {"bend_radius", "angle_from", "angle_to", "radii"},
}
COMMON_PART_FIELDS = {"kind": "str", "pos": "vec3", "rpy": "vec3", "name": "str"}


@dataclass(frozen=True)
class Param:
    """A shape parameter drawn uniformly from [low, high] (metres, or degrees for angles)."""

    name: str
    low: float
    high: float


@dataclass(frozen=True)
class MainAxisRule:
    """The sizing rule of the simple objects.

    `length` (drawn from its own range) is the largest dimension: the other sizes' ranges lie
    below it. With probability `near_equal_probability` the object is made nearly equal-sided
    (cube-like) instead: the others are drawn as usual and the length is set to
    ``max(others) * U(near_equal_ratio)``.
    """

    length: str
    others: tuple[str, ...]
    near_equal_probability: float
    near_equal_ratio: tuple[float, float]


@dataclass(frozen=True)
class Part:
    """One procedural part: `kind` from PART_FIELDS, placed at `pos` (m) and rotated by `rpy`
    (degrees, extrinsic x-y-z) in the object frame."""

    kind: str
    fields: tuple[tuple[str, Any], ...]
    pos: tuple[Expr, Expr, Expr] = (0.0, 0.0, 0.0)
    rpy: tuple[Expr, Expr, Expr] = (0.0, 0.0, 0.0)
    name: str = ""

    def get(self, key: str, default: Any = None) -> Any:
        return dict(self.fields).get(key, default)


@dataclass(frozen=True)
class MeshGeometry:
    """A user-supplied mesh file (OBJ/STL/GLB, read with trimesh) scaled by `scale`.

    Collision geometry is either `collision`, a file whose objects are convex parts, or a
    convex decomposition computed with pybullet's V-HACD (`decompose = "vhacd"`), cached.
    """

    path: Path
    scale: Expr
    collision: Path | None
    decompose: str | None


@dataclass(frozen=True)
class Keypoint:
    """A grasp-manifold keypoint, in the object frame (m): where the fingers' closing centre
    goes. On the surface (snapped to it), or `inside` the object (e.g. on the axis of a round
    body: a side line of such a body sits at an angle no image shows)."""

    name: str
    at: tuple[Expr, Expr, Expr]
    inside: bool = False


@dataclass(frozen=True)
class ObjectDef:
    name: str
    set: str
    description: str
    params: tuple[Param, ...]
    derived: tuple[tuple[str, Expr], ...]
    main_axis: MainAxisRule | None
    parts: tuple[Part, ...]
    mesh: MeshGeometry | None
    keypoints: tuple[Keypoint, ...]
    manifold: str
    symmetry: str
    density: float
    source: str
    digest: str  # content_digest of the definition file

    @property
    def num_keypoints(self) -> int:
        return len(self.keypoints)

    def permutations(self) -> tuple[tuple[int, ...], ...]:
        """The keypoint orders that describe the same manifold (identity first)."""
        k = self.num_keypoints
        ident = tuple(range(k))
        if self.symmetry == "reversible":
            return (ident, tuple(reversed(ident)))
        if self.symmetry == "cyclic":
            rots = [tuple((i + s) % k for i in range(k)) for s in range(k)]
            return tuple(rots + [tuple(reversed(r)) for r in rots])
        return (ident,)


# ----------------------------------------------------------------------------------------------
# validation helpers


class _Checker:
    """Reads fields from a parsed TOML table, raising DefinitionError that names the field."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, field: str, message: str) -> DefinitionError:
        return DefinitionError(self.source, field, message)

    def only(self, table: dict, allowed: set[str] | dict, where: str) -> None:
        for key in table:
            if key not in allowed:
                raise self.fail(f"{where}{key}", f"unknown field (allowed: {', '.join(sorted(allowed))})")

    def need(self, table: dict, key: str, where: str = "") -> Any:
        if key not in table:
            raise self.fail(f"{where}{key}", "missing")
        return table[key]

    def string(self, value: Any, field: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(value, str):
            raise self.fail(field, f"expected a string, got {_tname(value)}")
        if choices is not None and value not in choices:
            raise self.fail(field, f"{value!r} is not one of {', '.join(choices)}")
        return value

    def number(self, value: Any, field: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(field, f"expected a number, got {_tname(value)}")
        if not math.isfinite(value):
            raise self.fail(field, "not finite")
        return float(value)

    def integer(self, value: Any, field: str, low: int = 1, high: int = 10**7) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(field, f"expected an integer, got {_tname(value)}")
        if not low <= value <= high:
            raise self.fail(field, f"{value} is outside [{low}, {high}]")
        return value

    def expr(self, value: Any, field: str, names: set[str]) -> Expr:
        if isinstance(value, bool) or not isinstance(value, int | float | str):
            raise self.fail(field, f"expected a number or an expression string, got {_tname(value)}")
        try:
            unknown = names_in(value) - names
            if unknown:
                raise self.fail(field, f"unknown parameter {sorted(unknown)[0]!r}")
            # Evaluate once at the middle of the ranges: catches syntax and forbidden constructs.
            evaluate(value, dict.fromkeys(names, 0.05))
        except ExpressionError as e:
            raise self.fail(field, str(e)) from None
        return float(value) if not isinstance(value, str) else value

    def vec(self, value: Any, field: str, names: set[str], n: int = 3) -> tuple:
        if not isinstance(value, list) or len(value) != n:
            raise self.fail(field, f"expected a list of {n} numbers or expressions")
        return tuple(self.expr(v, f"{field}[{i}]", names) for i, v in enumerate(value))

    def range_(self, value: Any, field: str) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(field, "expected a range [low, high]")
        lo, hi = self.number(value[0], f"{field}[0]"), self.number(value[1], f"{field}[1]")
        if lo > hi:
            raise self.fail(field, f"inverted range [{lo}, {hi}]")
        return lo, hi


def _tname(v: Any) -> str:
    return {dict: "a table", list: "a list", str: "a string", bool: "a boolean"}.get(
        type(v), type(v).__name__
    )


def content_digest(data: dict) -> str:
    """SHA-256 of a parsed TOML table as canonical JSON: comments, key order and formatting
    of the file do not change it (it is recorded in official files), every value does."""
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":"), default=str,
                                     ensure_ascii=True).encode()).hexdigest()


def _read_toml(path: Path) -> tuple[dict, str]:
    """The parsed file and its content digest."""
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise DefinitionError(str(path), "file", f"cannot read: {e.strerror}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
        return data, content_digest(data)
    except UnicodeDecodeError:
        raise DefinitionError(str(path), "file", "not UTF-8 text") from None
    except tomllib.TOMLDecodeError as e:
        raise DefinitionError(str(path), "file", f"not valid TOML ({e})") from None


# ----------------------------------------------------------------------------------------------
# object definitions

_OBJECT_FIELDS = {"name", "set", "description", "params", "derived", "main_axis", "parts",
                  "mesh", "keypoints", "manifold", "symmetry", "density"}


def load_object_def(path: str | Path) -> ObjectDef:
    """Read and validate one object definition file."""
    path = Path(path)
    data, digest = _read_toml(path)
    c = _Checker(str(path))
    c.only(data, _OBJECT_FIELDS, "")

    name = c.string(c.need(data, "name"), "name")
    if not name.isidentifier() or not name.islower():
        raise c.fail("name", f"{name!r} must be a lower-case identifier")
    set_ = c.string(c.need(data, "set"), "set", SETS)
    description = c.string(data.get("description", ""), "description")
    manifold = c.string(c.need(data, "manifold"), "manifold", MANIFOLDS)
    symmetry = c.string(data.get("symmetry", "none"), "symmetry", SYMMETRIES)
    density = c.number(data.get("density", 400.0), "density")
    if not 10.0 <= density <= 20000.0:
        raise c.fail("density", f"{density} kg/m^3 is outside [10, 20000]")

    params_t = data.get("params", {})
    if not isinstance(params_t, dict):
        raise c.fail("params", "expected a table of name = [low, high]")
    params = []
    for pname, rng in params_t.items():
        if not pname.isidentifier():
            raise c.fail(f"params.{pname}", "not a valid name")
        lo, hi = c.range_(rng, f"params.{pname}")
        params.append(Param(pname, lo, hi))
    names = {p.name for p in params}

    derived_t = data.get("derived", {})
    if not isinstance(derived_t, dict):
        raise c.fail("derived", "expected a table of name = expression")
    derived = []
    for dname, e in derived_t.items():
        if dname in names or not dname.isidentifier():
            raise c.fail(f"derived.{dname}", "duplicate or invalid name")
        derived.append((dname, c.expr(e, f"derived.{dname}", names)))
        names.add(dname)

    main_axis = None
    if "main_axis" in data:
        m = data["main_axis"]
        if not isinstance(m, dict):
            raise c.fail("main_axis", "expected a table")
        c.only(m, {"length", "others", "near_equal_probability", "near_equal_ratio"}, "main_axis.")
        length = c.string(c.need(m, "length", "main_axis."), "main_axis.length")
        others = c.need(m, "others", "main_axis.")
        if not isinstance(others, list) or not all(isinstance(o, str) for o in others):
            raise c.fail("main_axis.others", "expected a list of parameter names")
        for f in [length, *others]:
            if f not in {p.name for p in params}:
                raise c.fail("main_axis", f"{f!r} is not a parameter")
        prob = c.number(m.get("near_equal_probability", 0.0), "main_axis.near_equal_probability")
        if not 0.0 <= prob <= 1.0:
            raise c.fail("main_axis.near_equal_probability", "must lie in [0, 1]")
        ratio = c.range_(m.get("near_equal_ratio", [1.0, 1.0]), "main_axis.near_equal_ratio")
        if ratio[0] < 1.0:
            raise c.fail("main_axis.near_equal_ratio", "must be >= 1 so the length stays the largest")
        main_axis = MainAxisRule(length, tuple(others), prob, ratio)

    parts = []
    parts_t = data.get("parts", [])
    if not isinstance(parts_t, list):
        raise c.fail("parts", "expected an array of tables [[parts]]")
    for i, pt in enumerate(parts_t):
        where = f"parts[{i}]"
        if not isinstance(pt, dict):
            raise c.fail(where, "expected a table")
        kind = c.string(c.need(pt, "kind", f"{where}."), f"{where}.kind", tuple(PART_FIELDS))
        schema = PART_FIELDS[kind]
        c.only(pt, {**schema, **COMMON_PART_FIELDS}, f"{where}.")
        for req in REQUIRED_PART_FIELDS[kind]:
            c.need(pt, req, f"{where}.")
        fields = []
        for key, typ in schema.items():
            if key not in pt:
                continue
            v, f = pt[key], f"{where}.{key}"
            if typ == "scalar":
                fields.append((key, c.expr(v, f, names)))
            elif typ == "vec3":
                fields.append((key, c.vec(v, f, names)))
            elif typ == "int":
                fields.append((key, c.integer(v, f, 3, 256)))
            elif typ == "list":
                if not isinstance(v, list) or not v:
                    raise c.fail(f, "expected a non-empty list")
                fields.append((key, tuple(c.expr(x, f"{f}[{j}]", names) for j, x in enumerate(v))))
            elif typ == "profile":
                if not isinstance(v, list) or len(v) < 2:
                    raise c.fail(f, "expected a list of at least two [r, z] pairs")
                fields.append((key, tuple(c.vec(x, f"{f}[{j}]", names, 2) for j, x in enumerate(v))))
        pos = c.vec(pt.get("pos", [0, 0, 0]), f"{where}.pos", names)
        rpy = c.vec(pt.get("rpy", [0, 0, 0]), f"{where}.rpy", names)
        parts.append(Part(kind, tuple(fields), pos, rpy, str(pt.get("name", ""))))

    mesh = None
    if "mesh" in data:
        mt = data["mesh"]
        if not isinstance(mt, dict):
            raise c.fail("mesh", "expected a table")
        c.only(mt, {"path", "scale", "collision", "decompose"}, "mesh.")
        mpath = _resolve_file(c, c.string(c.need(mt, "path", "mesh."), "mesh.path"), path, "mesh.path")
        col = None
        if "collision" in mt:
            col = _resolve_file(c, c.string(mt["collision"], "mesh.collision"), path, "mesh.collision")
        decompose = mt.get("decompose")
        if decompose is not None:
            c.string(decompose, "mesh.decompose", ("vhacd",))
        if col is None and decompose is None:
            raise c.fail("mesh", "needs `collision` (a file of convex parts) or decompose = \"vhacd\"")
        mesh = MeshGeometry(mpath, c.expr(mt.get("scale", 1.0), "mesh.scale", names), col, decompose)
    if bool(parts) == bool(mesh):
        raise c.fail("parts", "give either [[parts]] or [mesh], exactly one of them")

    kps_t = c.need(data, "keypoints")
    if not isinstance(kps_t, list):
        raise c.fail("keypoints", "expected an array of tables [[keypoints]]")
    if not 2 <= len(kps_t) <= MAX_KEYPOINTS:
        raise c.fail("keypoints", f"{len(kps_t)} keypoints; an object has 2 to {MAX_KEYPOINTS}")
    keypoints = []
    for i, kt in enumerate(kps_t):
        where = f"keypoints[{i}]"
        if not isinstance(kt, dict):
            raise c.fail(where, "expected a table")
        c.only(kt, {"name", "at", "inside"}, f"{where}.")
        kname = c.string(kt.get("name", f"kp{i + 1}"), f"{where}.name")
        inside = kt.get("inside", False)
        if not isinstance(inside, bool):
            raise c.fail(f"{where}.inside", "expected true or false")
        keypoints.append(Keypoint(kname, c.vec(c.need(kt, "at", f"{where}."), f"{where}.at", names), inside))
    if len({k.name for k in keypoints}) != len(keypoints):
        raise c.fail("keypoints", "keypoint names must be unique")
    if manifold == "surface" and len(keypoints) < 3:
        raise c.fail("keypoints", "a surface manifold needs at least 3 keypoints")

    return ObjectDef(
        name=name, set=set_, description=description, params=tuple(params),
        derived=tuple(derived), main_axis=main_axis, parts=tuple(parts), mesh=mesh,
        keypoints=tuple(keypoints), manifold=manifold, symmetry=symmetry, density=density,
        source=str(path), digest=digest,
    )


def _resolve_file(c: _Checker, value: str, def_path: Path, field: str) -> Path:
    """A mesh path: relative to the definition file, or ``pybullet_data:<path>``."""
    if value.startswith("pybullet_data:"):
        import pybullet_data

        p = Path(pybullet_data.getDataPath()) / value.split(":", 1)[1]
    else:
        p = (def_path.parent / value).resolve()
    if not p.is_file():
        raise c.fail(field, f"mesh file {value!r} not found")
    return p


# ----------------------------------------------------------------------------------------------
# split specs


@dataclass(frozen=True)
class SceneSpec:
    """Randomization ranges of a scene (metres, degrees, unitless weights); see splits/*.toml."""

    objects_per_scene: tuple[int, int]
    table_size: tuple[float, float]
    table_thickness: float
    drop_area: float
    drop_height: tuple[float, float]
    drop_spacing: float
    camera_elevation: tuple[float, float]
    camera_azimuth: tuple[float, float]
    camera_distance: tuple[float, float]
    camera_fov: tuple[float, float]
    target_jitter: float
    near: float
    far: float
    light_distance: tuple[float, float]
    light_elevation: tuple[float, float]
    light_color: tuple[float, float]
    light_ambient: tuple[float, float]
    light_diffuse: tuple[float, float]
    light_specular: tuple[float, float]
    shadows: bool
    max_settle_steps: int
    settle_linear_velocity: float
    settle_angular_velocity: float
    max_redraws: int


@dataclass(frozen=True)
class SplitSpec:
    name: str
    benchmark_version: str
    objects: tuple[str, ...]
    num_keypoints: int
    oks_sigma: float
    image_size: int
    subsets: tuple[tuple[str, int], ...]
    scene: SceneSpec
    source: str
    digest: str

    def subset_size(self, subset: str) -> int:
        return dict(self.subsets)[subset]


_SCENE_RANGES = ("table_size", "drop_height", "camera_elevation", "camera_azimuth",
                 "camera_distance", "camera_fov", "light_distance", "light_elevation",
                 "light_color", "light_ambient", "light_diffuse", "light_specular")
_SCENE_NUMBERS = ("table_thickness", "drop_area", "drop_spacing", "target_jitter", "near", "far",
                  "settle_linear_velocity", "settle_angular_velocity")
_SCENE_INTS = ("max_settle_steps", "max_redraws")


def load_split_spec(path: str | Path) -> SplitSpec:
    """Read and validate one split spec file."""
    path = Path(path)
    data, digest = _read_toml(path)
    c = _Checker(str(path))
    c.only(data, {"name", "benchmark_version", "objects", "num_keypoints", "oks_sigma",
                  "image_size", "subsets", "scene"}, "")
    name = c.string(c.need(data, "name"), "name")
    version = c.string(c.need(data, "benchmark_version"), "benchmark_version")
    objs = c.need(data, "objects")
    if not isinstance(objs, list) or not objs or not all(isinstance(o, str) for o in objs):
        raise c.fail("objects", "expected a non-empty list of object type names")
    if len(set(objs)) != len(objs):
        raise c.fail("objects", "duplicate object type")
    k = c.integer(c.need(data, "num_keypoints"), "num_keypoints", 2, MAX_KEYPOINTS)
    sigma = c.number(c.need(data, "oks_sigma"), "oks_sigma")
    if not 0 < sigma < 1:
        raise c.fail("oks_sigma", "must lie in (0, 1)")
    size = c.integer(data.get("image_size", 512), "image_size", 32, 4096)
    subsets_t = c.need(data, "subsets")
    if not isinstance(subsets_t, dict) or not subsets_t:
        raise c.fail("subsets", "expected a table of subset = scene count")
    subsets = []
    for sname, n in subsets_t.items():
        if sname not in ("train", "val", "test"):
            raise c.fail(f"subsets.{sname}", "subsets are train, val and test")
        subsets.append((sname, c.integer(n, f"subsets.{sname}", 1, 10**7)))
    st = c.need(data, "scene")
    if not isinstance(st, dict):
        raise c.fail("scene", "expected a table")
    allowed = set(_SCENE_RANGES) | set(_SCENE_NUMBERS) | set(_SCENE_INTS) | {
        "objects_per_scene", "shadows"}
    c.only(st, allowed, "scene.")
    kw: dict[str, Any] = {}
    for f in _SCENE_RANGES:
        kw[f] = c.range_(c.need(st, f, "scene."), f"scene.{f}")
    for f in _SCENE_NUMBERS:
        kw[f] = c.number(c.need(st, f, "scene."), f"scene.{f}")
    for f in _SCENE_INTS:
        kw[f] = c.integer(c.need(st, f, "scene."), f"scene.{f}", 1, 10**6)
    lo, hi = c.range_(c.need(st, "objects_per_scene", "scene."), "scene.objects_per_scene")
    if lo < 1 or lo != int(lo) or hi != int(hi):
        raise c.fail("scene.objects_per_scene", "expected whole numbers >= 1")
    kw["objects_per_scene"] = (int(lo), int(hi))
    shadows = c.need(st, "shadows", "scene.")
    if not isinstance(shadows, bool):
        raise c.fail("scene.shadows", "expected true or false")
    kw["shadows"] = shadows
    if not 0 < kw["near"] < kw["far"]:
        raise c.fail("scene.near", "need 0 < near < far")
    return SplitSpec(
        name=name, benchmark_version=version, objects=tuple(objs), num_keypoints=k,
        oks_sigma=sigma, image_size=size, subsets=tuple(subsets), scene=SceneSpec(**kw),
        source=str(path), digest=digest,
    )
