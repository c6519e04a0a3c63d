"""Generation: a split's scenes made in shards by worker processes, merged into a dataset folder.

    request.py    what a run is asked to make, checked before any work (Request, validate, plan)
    scene.py      one scene: simulate, render, annotate, encode (make_scene)
    worker.py     a worker process's shard of scenes (run_shard): the one way a scene is made
    executors.py  where shards run: a local process pool, or Ray
    run.py        generate(): identity, resume, repair, merge
    lock.py       the lock of the official data (make_lock)
    verify.py     is a dataset whole, official, reproducible here (verify)

run, lock and verify each depend on worker (and executors) and on dataset/layout.py, never on
each other.
"""

from graspme_bench.generate.request import Request, plan, validate
from graspme_bench.generate.run import dataset_lock, generate
from graspme_bench.generate.worker import run_shard

__all__ = ["Request", "dataset_lock", "generate", "plan", "run_shard", "validate"]
