"""Where shards run: a local pool of worker processes (recycled to bound their memory), or
Ray tasks. Both call `finish(indices, (records, timings))` in the driver as shards complete;
the order does not matter, since what is merged is read back from disk in index order."""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from pathlib import Path

from graspme_bench.errors import GraspmeError, MissingDependency
from graspme_bench.generate.request import Request
from graspme_bench.generate.worker import _ray_shard, run_shard
from graspme_bench.io import write_bytes_atomic
from graspme_bench.processes import main_left_alone

# pybullet never frees the meshes of visual shapes made from vertex arrays (about 60 kB an
# object, even across resetSimulation and reconnects), so a worker process is replaced after
# this many shards, which bounds its memory growth (docs/BENCHMARKS.md).
SHARDS_PER_WORKER = 10
WORKER_RETRIES = 2  # a shard whose worker process died is made again, this many times at most


def _start_helpers_deaf_to_sighup() -> None:
    """Start multiprocessing's resource tracker and forkserver with SIGHUP ignored (inherited
    across exec, and by the workers the forkserver forks): a SIGHUP to the whole process group
    (a closed terminal) then reaches the main process alone, which stops the workers itself.
    The tracker already ignores SIGINT and SIGTERM."""
    import signal
    from multiprocessing import forkserver, resource_tracker

    if threading.current_thread() is not threading.main_thread():
        return
    old = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        resource_tracker.ensure_running()
        forkserver.ensure_running()
    finally:
        signal.signal(signal.SIGHUP, old)


def run_shards(req: Request, subset: str, shards: list[list[int]], subset_dir: str, image_size: int,
         finish: Callable, log: Callable[[str], None] = lambda m: None) -> None:
    """Run the shards on pools of worker processes (one pybullet client each). A pool makes at
    most SHARDS_PER_WORKER shards per worker and is then replaced: that bounds a worker's
    memory (Python 3.11's max_tasks_per_child can deadlock, so we recycle by batches). The
    forkserver forks workers from a clean process that has our modules imported: cheap to
    start, and no pybullet state is inherited."""
    if req.executor == "ray":
        return _run_ray(req, subset, shards, subset_dir, image_size, finish)
    ctx = get_context("forkserver")
    ctx.set_forkserver_preload(["graspme_bench.generate.worker"])
    _start_helpers_deaf_to_sighup()
    workers = max(1, min(req.workers, len(shards)))
    batch = workers * SHARDS_PER_WORKER
    for start in range(0, len(shards), batch):
        todo = shards[start:start + batch]
        for attempt in range(1, WORKER_RETRIES + 2):
            todo = _run_pool(ctx, workers, req, subset, todo, subset_dir, image_size, finish)
            if not todo:
                break
            if attempt > WORKER_RETRIES:
                raise GraspmeError(f"a worker process died {attempt} times (out of memory or killed); "
                                   f"run the same command again to resume")
            log(f"a worker process died; making its {len(todo)} unfinished shard(s) again")


def _run_ray(req: Request, subset: str, shards: list[list[int]], subset_dir: str, image_size: int,
             finish: Callable) -> None:
    """Each shard a Ray task (retried when its worker dies; a worker process, with its pybullet
    client, serves SHARDS_PER_WORKER shards and is then replaced). Completion order does not
    matter: the merge reads the shard records back from disk in index order."""
    try:
        import ray
    except ImportError:
        raise MissingDependency("Ray (for the ray executor)", "ray") from None
    if not ray.is_initialized():
        kw = {"address": req.address} if req.address else {"num_cpus": req.workers}
        try:
            ray.init(include_dashboard=False, log_to_driver=False, logging_level="warning", **kw)
        except Exception as e:  # a wrong address, a cluster that is down
            raise GraspmeError(f"cannot start or reach Ray ({req.address or 'local'}): {e}") from None
    task = ray.remote(num_cpus=1, max_retries=WORKER_RETRIES, max_calls=SHARDS_PER_WORKER)(_ray_shard)
    refs = {task.remote(req.split, req.seed, subset, idx, subset_dir, image_size, req.renderer,
                        req.ray_return_files): idx for idx in shards}
    pending = list(refs)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    records, timings, files = ray.get(ref)
                except ray.exceptions.RayTaskError as e:
                    cause = e.cause if isinstance(getattr(e, "cause", None), GraspmeError) else None
                    raise (cause or GraspmeError(f"a Ray task failed: {e}")) from None
                except ray.exceptions.RayError as e:
                    raise GraspmeError(f"a Ray task failed {WORKER_RETRIES + 1} times: {e}") from None
                for rel, data in (files or {}).items():
                    write_bytes_atomic(Path(subset_dir) / rel, data, durable=False)
                finish(refs[ref], (records, timings))
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise


def _run_pool(ctx, workers, req, subset, shards, subset_dir, image_size, finish) -> list[list[int]]:
    """Run shards on one pool; the shards left unfinished when a worker process dies."""
    done: set[int] = set()
    with main_left_alone(), ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = {pool.submit(run_shard, req.split, req.seed, subset, idx, subset_dir, image_size,
                               req.renderer): n
                   for n, idx in enumerate(shards)}
        try:
            for fut in as_completed(futures):
                finish(shards[futures[fut]], fut.result())
                done.add(futures[fut])
        except BrokenProcessPool:
            pass
        except BaseException:
            # Interrupted (Ctrl-C, SIGTERM): stop the workers now rather than wait for their
            # shards (what they leave is temporary files, never a partial file under a final
            # name); the pool then fails its futures itself (cancelling them first trips
            # CPython 3.11's executor thread)
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
            raise
    return [s for n, s in enumerate(shards) if n not in done]
