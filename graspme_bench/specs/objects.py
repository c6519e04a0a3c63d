"""Object definitions (object_defs/*.toml) as frozen dataclasses, read and validated table by
table (docs/OBJECTS.md).

Everything about an object type lives in its data file; this module only reads and validates
it. A malformed file is refused with one line that names the file and the field.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from graspme_bench.specs.checker import Checker, Expr, read_toml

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

# ----------------------------------------------------------------------------------------------
# object definitions

_OBJECT_FIELDS = {"name", "set", "description", "params", "derived", "main_axis", "parts",
                  "mesh", "keypoints", "manifold", "symmetry", "density"}


def load_object_def(path: str | Path) -> ObjectDef:
    """Read and validate one object definition file, table by table."""
    path = Path(path)
    data, digest = read_toml(path)
    c = Checker(str(path))
    c.only(data, _OBJECT_FIELDS, "")
    name = c.string(c.need(data, "name"), "name")
    if not name.isidentifier() or not name.islower():
        raise c.fail("name", f"{name!r} must be a lower-case identifier")
    manifold = c.string(c.need(data, "manifold"), "manifold", MANIFOLDS)
    density = c.number(data.get("density", 400.0), "density")
    if not 10.0 <= density <= 20000.0:
        raise c.fail("density", f"{density} kg/m^3 is outside [10, 20000]")
    params = _params(c, data.get("params", {}))
    names = {p.name for p in params}
    derived = _derived(c, data.get("derived", {}), names)  # adds the derived names
    main_axis = _main_axis(c, data["main_axis"], params) if "main_axis" in data else None
    parts = _parts(c, data.get("parts", []), names)
    mesh = _mesh(c, data["mesh"], path, names) if "mesh" in data else None
    if bool(parts) == bool(mesh):
        raise c.fail("parts", "give either [[parts]] or [mesh], exactly one of them")
    return ObjectDef(
        name=name, set=c.string(c.need(data, "set"), "set", SETS),
        description=c.string(data.get("description", ""), "description"), params=params,
        derived=derived, main_axis=main_axis, parts=parts, mesh=mesh,
        keypoints=_keypoints(c, c.need(data, "keypoints"), names, manifold), manifold=manifold,
        symmetry=c.string(data.get("symmetry", "none"), "symmetry", SYMMETRIES), density=density,
        source=str(path), digest=digest,
    )


def _params(c: Checker, table: Any) -> tuple[Param, ...]:
    """[params]: name = [low, high], the ranges instances are drawn from."""
    if not isinstance(table, dict):
        raise c.fail("params", "expected a table of name = [low, high]")
    params = []
    for pname, rng in table.items():
        if not pname.isidentifier():
            raise c.fail(f"params.{pname}", "not a valid name")
        lo, hi = c.range_(rng, f"params.{pname}")
        params.append(Param(pname, lo, hi))
    return tuple(params)


def _derived(c: Checker, table: Any, names: set[str]) -> tuple[tuple[str, Expr], ...]:
    """[derived]: name = expression of the parameters and the derived names above it."""
    if not isinstance(table, dict):
        raise c.fail("derived", "expected a table of name = expression")
    derived = []
    for dname, e in table.items():
        if dname in names or not dname.isidentifier():
            raise c.fail(f"derived.{dname}", "duplicate or invalid name")
        derived.append((dname, c.expr(e, f"derived.{dname}", names)))
        names.add(dname)
    return tuple(derived)


def _main_axis(c: Checker, m: Any, params: tuple[Param, ...]) -> MainAxisRule:
    """[main_axis]: which parameter is the length, and how often the sizes are nearly equal."""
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
    return MainAxisRule(length, tuple(others), prob, ratio)


def _parts(c: Checker, table: Any, names: set[str]) -> tuple[Part, ...]:
    """[[parts]]: the procedural pieces of the shape."""
    if not isinstance(table, list):
        raise c.fail("parts", "expected an array of tables [[parts]]")
    return tuple(_part(c, pt, f"parts[{i}]", names) for i, pt in enumerate(table))


def _part(c: Checker, pt: Any, where: str, names: set[str]) -> Part:
    if not isinstance(pt, dict):
        raise c.fail(where, "expected a table")
    kind = c.string(c.need(pt, "kind", f"{where}."), f"{where}.kind", tuple(PART_FIELDS))
    schema = PART_FIELDS[kind]
    c.only(pt, {**schema, **COMMON_PART_FIELDS}, f"{where}.")
    for req in REQUIRED_PART_FIELDS[kind]:
        c.need(pt, req, f"{where}.")
    fields = []
    for key, typ in schema.items():
        if key in pt:
            fields.append((key, _part_field(c, pt[key], typ, f"{where}.{key}", names)))
    pos = c.vec(pt.get("pos", [0, 0, 0]), f"{where}.pos", names)
    rpy = c.vec(pt.get("rpy", [0, 0, 0]), f"{where}.rpy", names)
    return Part(kind, tuple(fields), pos, rpy, str(pt.get("name", "")))


def _part_field(c: Checker, v: Any, typ: str, f: str, names: set[str]) -> Any:
    """One field of a part, by its kind in PART_FIELDS."""
    if typ == "scalar":
        return c.expr(v, f, names)
    if typ == "vec3":
        return c.vec(v, f, names)
    if typ == "int":
        return c.integer(v, f, 3, 256)
    if typ == "list":
        if not isinstance(v, list) or not v:
            raise c.fail(f, "expected a non-empty list")
        return tuple(c.expr(x, f"{f}[{j}]", names) for j, x in enumerate(v))
    if not isinstance(v, list) or len(v) < 2:  # profile
        raise c.fail(f, "expected a list of at least two [r, z] pairs")
    return tuple(c.vec(x, f"{f}[{j}]", names, 2) for j, x in enumerate(v))


def _mesh(c: Checker, mt: Any, path: Path, names: set[str]) -> MeshGeometry:
    """[mesh]: a mesh file and its convex collision parts (a file of them, or V-HACD)."""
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
    return MeshGeometry(mpath, c.expr(mt.get("scale", 1.0), "mesh.scale", names), col, decompose)


def _keypoints(c: Checker, table: Any, names: set[str], manifold: str) -> tuple[Keypoint, ...]:
    """[[keypoints]]: 2 to MAX_KEYPOINTS points in the object frame, in manifold order."""
    if not isinstance(table, list):
        raise c.fail("keypoints", "expected an array of tables [[keypoints]]")
    if not 2 <= len(table) <= MAX_KEYPOINTS:
        raise c.fail("keypoints", f"{len(table)} keypoints; an object has 2 to {MAX_KEYPOINTS}")
    keypoints = []
    for i, kt in enumerate(table):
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
    return tuple(keypoints)


def _resolve_file(c: Checker, value: str, def_path: Path, field: str) -> Path:
    """A mesh path: relative to the definition file, or ``pybullet_data:<path>``."""
    if value.startswith("pybullet_data:"):
        import pybullet_data

        p = Path(pybullet_data.getDataPath()) / value.split(":", 1)[1]
    else:
        p = (def_path.parent / value).resolve()
    if not p.is_file():
        raise c.fail(field, f"mesh file {value!r} not found")
    return p
