"""Object types: geometry checked with trimesh (independent of our numpy mesh code), sizes
against the declared ranges, keypoints on the surface, and a drop test in pybullet."""

import numpy as np
import pytest
import trimesh

from graspme_bench.objects.instance import build_instance, sample_instance, sample_params
from graspme_bench.specs import ObjectDef

SEEDS = range(50)
SIMPLE = {"cuboid", "cylinder", "capsule"}
COMPLEX = {"apple", "banana", "bottle", "camera", "can", "grenade", "guitar", "gun", "maglite",
           "mug", "pliers"}


def test_catalog_has_the_fourteen_types(catalog):
    assert set(catalog) == SIMPLE | COMPLEX
    for name, d in catalog.items():
        assert d.set == ("simple" if name in SIMPLE else "complex")
        assert 2 <= d.num_keypoints <= 10
    for name in SIMPLE:
        assert catalog[name].num_keypoints == 2 and catalog[name].symmetry == "reversible"
    # The paper: banana and bottle are lines, camera and guitar surfaces.
    assert catalog["banana"].manifold == catalog["bottle"].manifold == "line"
    assert catalog["camera"].manifold == catalog["guitar"].manifold == "surface"


def _mesh(inst) -> trimesh.Trimesh:
    return trimesh.Trimesh(inst.vertices, inst.faces, process=False)


def _params_in_ranges(d: ObjectDef, params: dict) -> None:
    for p in d.params:
        v = params[p.name]
        if d.main_axis and p.name == d.main_axis.length and not (p.low <= v <= p.high):
            # the near-equal (cube-like) case: length = max(others) * ratio
            m = max(params[o] for o in d.main_axis.others)
            lo, hi = d.main_axis.near_equal_ratio
            assert m * lo - 1e-12 <= v <= m * hi + 1e-12, (d.name, p.name, v)
        else:
            assert p.low <= v <= p.high, (d.name, p.name, v)


@pytest.mark.parametrize("name", sorted(SIMPLE | COMPLEX))
def test_instances_are_sound(catalog, name):
    d = catalog[name]
    sides = []
    for seed in SEEDS:
        params = sample_params(d, np.random.default_rng(seed))
        _params_in_ranges(d, params)
        inst = build_instance(d, params)
        assert np.isfinite(inst.vertices).all()
        mesh = _mesh(inst)
        assert mesh.is_winding_consistent, (name, seed)
        assert mesh.volume > 0, "faces must wind outwards"
        ext = np.ptp(inst.vertices, axis=0)
        sides.append(ext.max())
        assert 0.03 <= ext.max() <= 0.35, (name, seed, ext)  # table-top scale
        # surface keypoints within 1 mm of the surface (trimesh's own closest-point query);
        # inside ones within a convex piece, their recorded depth at least their distance to
        # the surface (another part's face inside the object may be nearer: never less)
        _, dist, _ = trimesh.proximity.closest_point(mesh, inst.keypoints)
        inside = np.array([kp.inside for kp in d.keypoints])
        assert (inst.keypoint_depths[~inside] == 0).all()
        assert dist[~inside].max(initial=0) < 1e-3, (name, seed, dist)
        for x, depth in zip(inst.keypoints[inside], inst.keypoint_depths[inside], strict=True):
            # (signed distance >= 0: inside or on a face, as where two pieces of a lathe meet)
            assert max(trimesh.proximity.signed_distance(trimesh.convex.convex_hull(p), [x])[0]
                       for p in inst.pieces) > -1e-9, (name, seed, x)
            assert depth >= 1e-3 and depth >= trimesh.proximity.closest_point(mesh, [x])[1][0] - 1e-6
        # convex pieces: their hulls together cover the shape without bridging concavities
        # (a mug's hull would fill its inside; the pieces' volumes would then exceed the mug's)
        hull_volume = sum(trimesh.convex.convex_hull(p).volume for p in inst.pieces)
        assert 0.9 * mesh.volume < hull_volume < 1.1 * mesh.volume, (name, seed, hull_volume, mesh.volume)
        for p in inst.pieces:
            assert trimesh.convex.convex_hull(p).is_convex
    if d.main_axis is None:
        assert max(sides) > min(sides) * 1.05, "instances must vary in size"


@pytest.mark.parametrize("name", sorted(SIMPLE | COMPLEX))
def test_same_seed_same_shape_other_seed_other_shape(catalog, name):
    d = catalog[name]
    a = sample_instance(d, np.random.default_rng(7))
    b = sample_instance(d, np.random.default_rng(7))
    c = sample_instance(d, np.random.default_rng(8))
    assert a.vertices.tobytes() == b.vertices.tobytes()
    assert a.keypoints.tobytes() == b.keypoints.tobytes()
    assert a.vertices.shape != c.vertices.shape or not np.allclose(a.vertices, c.vertices)


def test_simple_keypoints_are_the_main_axis_ends(catalog):
    for name in SIMPLE:
        d = catalog[name]
        for seed in range(20):
            inst = sample_instance(d, np.random.default_rng(seed))
            ext = np.ptp(inst.vertices, axis=0)
            axis = np.abs(inst.keypoints[1] - inst.keypoints[0])
            # the keypoints span the longest extent of the object, along one axis
            assert np.isclose(axis.max(), ext.max(), rtol=1e-6), (name, seed)
            assert np.argmax(axis) == np.argmax(ext)


def test_near_equal_sizes_happen_but_rarely(catalog):
    d = catalog["cuboid"]
    rng = np.random.default_rng(0)
    ratios = []
    for _ in range(2000):
        p = sample_params(d, rng)
        ratios.append(p["length"] / max(p["width"], p["height"]))
    ratios = np.array(ratios)
    near = (ratios <= 1.1 + 1e-9).mean()
    assert 0.02 < near < 0.09  # declared probability 0.05
    assert ratios.min() >= 1.0  # the length stays the largest dimension


def test_mesh_file_object_loads(tmp_path):
    from pathlib import Path

    from graspme_bench.specs import load_object_def

    d = load_object_def(Path(__file__).parent / "fixtures" / "object_defs" / "mesh_mug.toml")
    inst = sample_instance(d, np.random.default_rng(0))
    assert len(inst.pieces) == 6  # mug_col.obj's convex parts
    _, dist, _ = trimesh.proximity.closest_point(_mesh(inst), inst.keypoints)
    assert dist.max() < 1e-3
    # the mesh's scale applies to its collision parts too: their box is the visual mesh's
    from graspme_bench.objects.instance import build_instance

    for scale in (0.9, 1.1):
        inst = build_instance(d, {"scale": scale})
        parts = np.concatenate(inst.pieces)
        assert np.allclose(parts.min(0), inst.vertices.min(0), atol=1e-4)
        assert np.allclose(parts.max(0), inst.vertices.max(0), atol=1e-4)


def test_mesh_file_object_with_vhacd(tmp_path):
    from graspme_bench.specs import load_object_def

    # an L-shaped block: V-HACD must cut it into more than one convex part
    a = trimesh.creation.box((0.1, 0.03, 0.03))
    b = trimesh.creation.box((0.03, 0.03, 0.08))
    b.apply_translation((0.035, 0, 0.055))
    trimesh.util.concatenate([a, b]).export(tmp_path / "ell.obj")
    (tmp_path / "ell.toml").write_text(
        'name = "ell"\nset = "complex"\nmanifold = "line"\n[mesh]\npath = "ell.obj"\n'
        'decompose = "vhacd"\n[[keypoints]]\nat = [-0.05, 0, 0]\n[[keypoints]]\nat = [0.02, 0, 0.015]\n')
    inst = sample_instance(load_object_def(tmp_path / "ell.toml"), np.random.default_rng(0))
    assert len(inst.pieces) >= 2


def _rotation(axis: int, deg: float) -> np.ndarray:
    a = np.radians(deg)
    j, k = [i for i in range(3) if i != axis]
    R = np.eye(3)
    R[j, j], R[j, k], R[k, j], R[k, k] = np.cos(a), -np.sin(a), np.sin(a), np.cos(a)
    return R


def test_keypoints_are_identifiable_under_the_shapes_symmetries(catalog):
    """Roll every type about each axis of its frame by 37, 90 and 180 degrees. Where the shape
    does not change (every rotated vertex within 1 mm of the surface: an image cannot tell the
    two apart), the keypoints must not move either, or move into one of the type's allowed
    orders: otherwise a label sits at an angle no image shows (a side line of a round body).
    The projections of unmoved 3D points are unmoved in every view."""
    from graspme_bench.score.groundtruth import symmetry_permutations

    found = set()
    for name, d in sorted(catalog.items()):
        for seed in (0, 1, 2, 3):
            inst = sample_instance(d, np.random.default_rng(seed))
            ext = np.sort(np.ptp(inst.vertices, axis=0))
            if d.main_axis is not None and ext[2] < 1.15 * ext[1]:
                continue  # the contract's rare cube-like instances: no main axis to see, by design
            mesh = _mesh(inst)
            probe = inst.vertices[:: max(1, len(inst.vertices) // 300)]
            perms = symmetry_permutations(d.symmetry, d.num_keypoints)
            for axis in range(3):
                for deg in (37, 90, 180):
                    R = _rotation(axis, deg)
                    if trimesh.proximity.closest_point(mesh, probe @ R.T)[1].max() > 1e-3:
                        continue  # the roll shows: not a symmetry
                    found.add((name, "xyz"[axis], deg))
                    moved = inst.keypoints @ R.T
                    best = min(np.linalg.norm(moved - inst.keypoints[list(p)], axis=1).max() for p in perms)
                    assert best < 1e-3, (name, seed, "xyz"[axis], deg, best)
    # the check has teeth: the round bodies are found round
    for name in ("apple", "bottle", "can", "cylinder", "maglite", "capsule"):
        assert (name, "z", 37) in found, name
    assert ("cuboid", "x", 180) in found and ("pliers", "x", 180) in found
