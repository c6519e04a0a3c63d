import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = Path(__file__).resolve().parent / "fixtures"

# Modules whose tests train models, run physics trials or regenerate scenes in other processes:
# `pytest -m "not slow"` leaves them out for iterating; CI and the README's command run them all.
SLOW_MODULES = {"test_maskrcnn", "test_gpu_reference", "test_grasp", "test_check_grasps", "test_readme_tour",
                "test_cpu_independence", "test_ultralytics_plugin", "test_ray_executor", "test_reliability",
                "test_objects", "test_grasp_track", "test_planner_grasps", "test_at_rest", "test_drop",
                "test_torch_data", "test_collision_geometry", "test_clutter", "test_clutter_board"}


# The longest modules first (measured: pyproject's addopts runs each module whole in one worker):
# started last, one of them would keep a worker busy after the others have finished.
LONGEST_FIRST = ("test_maskrcnn", "test_grasp", "test_grasp_track", "test_cpu_independence",
                 "test_reliability", "test_objects", "test_gpu_reference", "test_readme_tour",
                 "test_ultralytics_plugin", "test_clutter_board", "test_clutter", "test_score",
                 "test_cli_mistakes", "test_fuzz", "test_planner_grasps")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module.__name__.rsplit(".", 1)[-1] in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)
    rank = {m: n for n, m in enumerate(LONGEST_FIRST)}
    order = {id(item): n for n, item in enumerate(items)}
    items.sort(key=lambda it: (rank.get(it.module.__name__.rsplit(".", 1)[-1], len(rank)), order[id(it)]))


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    # Caches (V-HACD results, generated ground truth) go to a per-run folder, not the home.
    os.environ["GRASPME_CACHE"] = str(tmp_path_factory.mktemp("cache"))


@pytest.fixture(scope="session")
def catalog():
    from graspme_bench.objects.catalog import load_catalog

    return load_catalog()


def _generate(tmp_path_factory, name, split, subset, scenes, size=128, workers=1):
    from graspme_bench.generate import Request, generate

    out = tmp_path_factory.mktemp(name)
    generate(Request(split=split, seed=0, subsets=(subset,), scenes=scenes, workers=workers,
                     out=out, image_size=size, shard_size=3), progress=False, log=lambda m: None)
    return out


@pytest.fixture(scope="session")
def part_root(tmp_path_factory):
    return _generate(tmp_path_factory, "part", "part", "test", 7)


@pytest.fixture(scope="session")
def part_ds(part_root):
    return part_root / "test"


@pytest.fixture(scope="session")
def simple_ds(tmp_path_factory):
    return _generate(tmp_path_factory, "simple", "simple", "test", 10) / "test"


@pytest.fixture(scope="session")
def unseen_ds(tmp_path_factory):
    return _generate(tmp_path_factory, "unseen", "unseen", "val", 4) / "val"


@pytest.fixture(scope="session")
def complex_ds(tmp_path_factory):
    """Two cluttered scenes (4 and 5 objects touching): where shared physics state shows."""
    return _generate(tmp_path_factory, "complex", "complex", "test", 2) / "test"
