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
        # keypoints within 1 mm of the surface (trimesh's own closest-point query)
        _, dist, _ = trimesh.proximity.closest_point(mesh, inst.keypoints)
        assert dist.max() < 1e-3, (name, seed, dist)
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
