"""Object instances: shape parameters drawn from a definition's ranges, and the mesh, convex
pieces and keypoints they give. Pure functions of (definition, generator)."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from graspme_bench import exact
from graspme_bench.errors import DefinitionError
from graspme_bench.objects import meshes
from graspme_bench.specs import ObjectDef, Part
from graspme_bench.specs.expr import evaluate

# A keypoint expression is snapped to the nearest surface point; further than this from the
# surface means the definition is wrong, not that the surface moved a little.
MAX_SNAP_M = 0.005


@dataclass(frozen=True)
class ObjectInstance:
    """One sampled object in its own frame (metres).

    `keypoints` [k, 3] lie on the surface or inside; `keypoint_depths` [k] is each one's
    distance to the surface (0 for a surface keypoint: visibility allows that much of its own
    object in front of it); `pieces` are the convex collision pieces; `inertial_origin` is the
    centre of mass (uniform density over the pieces).
    """

    type: str
    params: dict[str, float]
    vertices: np.ndarray  # [V, 3]
    faces: np.ndarray  # [F, 3]
    pieces: tuple[np.ndarray, ...]
    part_of_piece: tuple[int, ...]
    keypoints: np.ndarray  # [k, 3]
    keypoint_depths: np.ndarray  # [k], metres
    volume: float
    mass: float
    inertial_origin: np.ndarray = field(repr=False)

    def digest(self) -> str:
        """SHA-256 of the geometry: names a collision file uniquely."""
        h = hashlib.sha256()
        for p in self.pieces:
            h.update(np.ascontiguousarray(p, dtype=np.float64).tobytes())
        return h.hexdigest()


def sample_params(defn: ObjectDef, rng: np.random.Generator) -> dict[str, float]:
    """Shape parameters of one instance, drawn from `rng` in the definition's order.

    The simple objects' main-axis rule always draws two more numbers (coin, ratio), whichever
    way the coin falls, so the generator's state afterwards does not depend on it.
    """
    params = {p.name: float(rng.uniform(p.low, p.high)) for p in defn.params}
    rule = defn.main_axis
    if rule is not None:
        coin, ratio = float(rng.random()), float(rng.uniform(*rule.near_equal_ratio))
        if coin < rule.near_equal_probability:
            params[rule.length] = max(params[o] for o in rule.others) * ratio
    return params


def build_instance(defn: ObjectDef, params: dict[str, float]) -> ObjectInstance:
    """The mesh, convex pieces and keypoints of `defn` with the given shape parameters."""
    values = dict(params)
    for name, e in defn.derived:
        values[name] = evaluate(e, values)
    if defn.mesh is not None:
        verts, faces, pieces, owner = _mesh_file_geometry(defn, values)
        solids = [(verts, faces)]
    else:
        vs, fs, pieces, owner, off, solids = [], [], [], [], 0, []
        for i, part in enumerate(defn.parts):
            try:
                m = _build_part(part, values)
            except ValueError as e:
                raise DefinitionError(defn.source, f"parts[{i}]", str(e)) from None
            vs.append(m.vertices)
            fs.append(m.faces + off)
            solids.append((m.vertices, m.faces))
            off += len(m.vertices)
            pieces.extend(m.pieces)
            owner.extend([i] * len(m.pieces))
        verts, faces = np.concatenate(vs), np.concatenate(fs)
    if not np.isfinite(verts).all():
        raise DefinitionError(defn.source, "parts", "the mesh has non-finite vertices")

    raw = np.array([[evaluate(e, values) for e in kp.at] for kp in defn.keypoints])
    inside = np.array([kp.inside for kp in defn.keypoints])
    snapped = raw.copy()  # interior keypoints stay where they are defined
    if (~inside).any():
        snapped[~inside] = meshes.closest_points(raw[~inside], verts, faces)
    dist = exact.norm(snapped - raw)
    far = np.flatnonzero(~inside & (dist > MAX_SNAP_M))
    if len(far):
        i = int(far[np.argmax(dist[far])])
        raise DefinitionError(defn.source, f"keypoints[{i}].at",
                              f"{dist[i] * 1000:.1f} mm from the surface (at most "
                              f"{MAX_SNAP_M * 1000:.0f} mm), params {params}")
    keypoints, depths = snapped.copy(), np.zeros(len(raw))
    if inside.any():
        keypoints[inside], depths[inside] = raw[inside], _depth_inside(raw[inside], solids)
        bad = np.flatnonzero(inside)[depths[inside] <= 0]
        if len(bad):
            raise DefinitionError(defn.source, f"keypoints[{int(bad[0])}].at",
                                  f"marked inside but not inside the object, params {params}")

    # Mass properties from the closed visual surface (uniform density). Parts that overlap
    # count twice, a small error that only shifts the inertia a little.
    total, com = meshes.volume_and_centroid(verts, faces)
    if total <= 0:  # an open user mesh: fall back to its bounding box
        total, com = float(np.prod(np.ptp(verts, axis=0))), verts.mean(axis=0)
    return ObjectInstance(
        type=defn.name, params=dict(params), vertices=verts, faces=faces.astype(np.int64),
        pieces=tuple(pieces), part_of_piece=tuple(owner), keypoints=keypoints,
        keypoint_depths=depths, volume=total,
        mass=max(0.02, defn.density * total), inertial_origin=com,
    )


def _depth_inside(points: np.ndarray, solids: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Each point's distance to the surface of the object made of closed `solids` (its parts):
    the largest distance to the surface of a part that contains it (the surfaces of other parts
    inside that one are not the object's surface); 0 where no part contains it."""
    out = np.zeros(len(points))
    for v, f in solids:
        # a part's winding number is 0 outside its bounding box: only the points in it count
        box = np.flatnonzero(((points >= v.min(axis=0)) & (points <= v.max(axis=0))).all(axis=1))
        if not len(box):
            continue
        within = box[meshes.winding_numbers(points[box], v, f) > 0.5]
        if len(within):
            d = exact.norm(meshes.closest_points(points[within], v, f) - points[within])
            out[within] = np.maximum(out[within], d)
    return out


def sample_instance(defn: ObjectDef, rng: np.random.Generator) -> ObjectInstance:
    return build_instance(defn, sample_params(defn, rng))


def _build_part(part: Part, values: dict[str, float]) -> meshes.PartMesh:
    ev = lambda e: evaluate(e, values)  # noqa: E731
    g = part.get
    k = part.kind
    if k == "box":
        m = meshes.box(tuple(ev(x) for x in g("size")))
    elif k == "cylinder":
        ry = g("radius_y")
        m = meshes.cylinder(ev(g("radius")), ev(g("height")), None if ry is None else ev(ry),
                            g("segments", 32))
    elif k == "capsule":
        m = meshes.capsule(ev(g("radius")), ev(g("height")), g("segments", 24))
    elif k == "ellipsoid":
        m = meshes.ellipsoid(tuple(ev(x) for x in g("radii")), g("segments", 24))
    elif k == "lathe":
        m = meshes.lathe([(ev(r), ev(z)) for r, z in g("profile")], g("segments", 32))
    elif k == "cup":
        m = meshes.cup(ev(g("radius")), ev(g("height")), ev(g("wall")), ev(g("bottom")),
                       g("segments", 24))
    elif k == "arc_tube":
        m = meshes.arc_tube(ev(g("bend_radius")), ev(g("angle_from")), ev(g("angle_to")),
                            [ev(r) for r in g("radii")], g("segments", 12), g("sides", 16))
    else:  # the loader admits only the kinds above
        raise ValueError(f"unknown part kind {k!r}")
    sizes = [ev(x) for x in (g("size") or ())] + [ev(g(f)) for f in ("radius", "height") if g(f) is not None]
    if any(s <= 0 for s in sizes):
        raise ValueError(f"{k}: sizes must be positive, got {sizes}")
    rot = meshes.rotation_rpy(tuple(ev(a) for a in part.rpy))
    return m.transformed(rot, np.array([ev(x) for x in part.pos]))


def _mesh_file_geometry(defn: ObjectDef, values: dict[str, float]):
    """Visual mesh and convex pieces of a user mesh file (trimesh reads it; V-HACD or a file of
    convex parts gives the pieces)."""
    import trimesh

    assert defn.mesh is not None
    scale = evaluate(defn.mesh.scale, values)
    loaded = trimesh.load(str(defn.mesh.path), force="mesh", process=False)
    verts = np.asarray(loaded.vertices, dtype=np.float64) * scale
    faces = np.asarray(loaded.faces, dtype=np.int64)
    col = defn.mesh.collision or _vhacd(defn.mesh.path)
    pieces = [p * scale for p in read_obj_pieces(col)]
    if not pieces:
        raise DefinitionError(defn.source, "mesh.collision", "no convex parts in the file")
    return verts, faces, pieces, [0] * len(pieces)


def read_obj_pieces(path: Path) -> list[np.ndarray]:
    """The vertex sets of each object ('o' or 'g' group) of an OBJ file of convex parts."""
    groups: list[list[int]] = [[]]
    verts: list[tuple[float, float, float]] = []
    for line in Path(path).read_text(errors="replace").splitlines():
        tok = line.split()
        if not tok:
            continue
        if tok[0] in ("o", "g") and groups[-1]:
            groups.append([])
        elif tok[0] == "v":
            verts.append((float(tok[1]), float(tok[2]), float(tok[3])))
        elif tok[0] == "f":
            groups[-1].extend(int(t.split("/")[0]) for t in tok[1:])
    v = np.array(verts, dtype=np.float64)
    out = []
    for g in groups:
        if g:
            idx = np.unique([i - 1 if i > 0 else len(v) + i for i in g])
            out.append(v[idx])
    return out


def _vhacd(mesh_path: Path) -> Path:
    """Convex decomposition with pybullet's V-HACD, cached by the mesh file's digest."""
    import os

    from graspme_bench.sim.bullet import pb as pybullet

    digest = hashlib.sha256(mesh_path.read_bytes()).hexdigest()[:16]
    cache = Path(os.environ.get("GRASPME_CACHE", Path.home() / ".cache" / "graspme-bench")) / "vhacd"
    cache.mkdir(parents=True, exist_ok=True)
    out = cache / f"{digest}.obj"
    if not out.exists():
        tmp = cache / f"{digest}.{os.getpid()}.tmp.obj"
        log = cache / f"{digest}.{os.getpid()}.log"
        cid = pybullet.connect(pybullet.DIRECT)
        try:
            pybullet.vhacd(str(mesh_path), str(tmp), str(log), physicsClientId=cid)
        finally:
            pybullet.disconnect(cid)
        log.unlink(missing_ok=True)
        os.replace(tmp, out)
    return out
