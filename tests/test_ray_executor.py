"""--executor ray gives the same bytes as the local pool (a local Ray instance, 2 CPUs)."""

import pytest

from graspme_bench.generate import Request, generate
from tests.helpers import tree_digest

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'graspme-bench[ray]')")


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    marker = tmp_path_factory.mktemp("crash") / "crashed"
    # a worker dies once, at scene 4: Ray must retry its task
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="warning",
             runtime_env={"env_vars": {"GRASPME_CRASH_ONCE": f"4:{marker}"}})
    yield marker
    ray.shutdown()


@pytest.mark.parametrize("return_files", [False, True])
def test_ray_output_is_byte_identical_to_local(tmp_path, part_root, local_ray, return_files):
    out = tmp_path / "ray"
    generate(Request(split="part", seed=0, subsets=("test",), scenes=7, workers=2, out=out, image_size=128,
                     shard_size=3, executor="ray", ray_return_files=return_files),
             progress=False, log=lambda m: None)
    assert tree_digest(out) == tree_digest(part_root)


def test_a_dead_ray_worker_is_retried(tmp_path, part_root, local_ray):
    """Alone or after the others: arm the crash afresh, so this run has a worker die at scene 4;
    Ray retries its task and the bytes are still the local pool's."""
    local_ray.unlink(missing_ok=True)
    out = tmp_path / "ray"
    generate(Request(split="part", seed=0, subsets=("test",), scenes=7, workers=2, out=out, image_size=128,
                     shard_size=3, executor="ray"), progress=False, log=lambda m: None)
    assert local_ray.exists(), "the injected crash did not happen"
    assert tree_digest(out) == tree_digest(part_root)
