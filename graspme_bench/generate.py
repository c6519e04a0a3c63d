"""`graspme-bench generate`: a split's scenes, in shards, on a process pool, resumable.

Layout and guarantees (docs/FORMAT.md):
- every file is written to a temporary name and renamed, so a final name holds a whole file;
- a shard's records are kept in DIR/<subset>/.shards/ until the subset is merged, so a killed
  run, started again with the same arguments, makes only the missing shards and ends with the
  same bytes as an uninterrupted run; the merge then removes .shards/;
- DIR/dataset.json fixes the dataset's identity (split, seed, image size, renderer, spec
  digest); a run with other arguments is refused, and DIR/.lock keeps two runs apart.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass
from importlib.metadata import version
from multiprocessing import get_context
from pathlib import Path

from graspme_bench import __version__
from graspme_bench.annotate import categories
from graspme_bench.dataset.writer import dumps, read_subset_records, write_subset
from graspme_bench.errors import GraspmeError
from graspme_bench.io import write_bytes_atomic
from graspme_bench.pipeline import DEPTH_SCALE_MM, Timings, make_scene
from graspme_bench.progress import Progress
from graspme_bench.splits import get_split, split_objects

SHARD_SIZE = 8
# pybullet never frees the meshes of visual shapes made from vertex arrays (about 60 kB an
# object, even across resetSimulation and reconnects), so a worker process is replaced after
# this many shards, which bounds its memory growth (docs/BENCHMARKS.md).
SHARDS_PER_WORKER = 10
WORKER_RETRIES = 2  # a shard whose worker process died is made again, this many times at most
RENDERERS = ("tiny", "egl")  # tiny (TinyRenderer) is canonical; egl is never official
IDENTITY = ("split", "seed", "image_size", "renderer", "benchmark_version", "split_spec_sha256")


@dataclass(frozen=True)
class Request:
    split: str
    seed: int
    out: Path
    subsets: tuple[str, ...] = ()  # empty: every subset of the split
    scenes: int | None = None  # first N scenes of each subset; None: the official size
    workers: int = 1
    image_size: int | None = None  # None: the split's size (512)
    renderer: str = "tiny"
    executor: str = "local"  # local (process pool) or ray
    address: str | None = None  # Ray cluster address; None: a local Ray instance
    ray_return_files: bool = False  # Ray workers send their files to the driver (no shared disk)
    shard_size: int | None = None  # scenes per shard; None: up to SHARD_SIZE, small runs smaller
    repair: bool = False  # check made scenes against the index and make damaged ones again


# -- the worker side --------------------------------------------------------------------------

_WORKER: dict = {}


def _simulator(renderer: str = "tiny"):
    from graspme_bench.sim.physics import Simulator

    # One client per renderer and process, kept: pybullet's EGL plugin crashes when it is loaded
    # again in a process that disconnected an EGL client before.
    key = f"sim-{renderer}"
    if key not in _WORKER:
        _WORKER[key] = sim = Simulator(renderer=renderer)
        if renderer == "egl":  # the plugin prints when it is unloaded: close it quietly at exit
            import atexit

            from graspme_bench.sim.bullet import quiet

            def close_quietly():
                with quiet():
                    sim.close()

            atexit.register(close_quietly)
    return _WORKER[key]


def run_shard(split: str, seed: int, subset: str, indices: list[int], subset_dir: str | None,
              image_size: int, renderer: str = "tiny",
              files: dict[str, bytes] | None = None) -> tuple[list[dict], Timings]:
    """Make the scenes `indices` (writing their PNGs under subset_dir); their records and timings.
    Errors come back as plain GraspmeError so they cross process boundaries intact."""
    try:
        spec = get_split(split)
        objects = split_objects(spec)
        sim = _simulator(renderer)
        records, total = [], Timings()
        out = Path(subset_dir) if subset_dir else None
        for i in indices:
            _injected_fault(i)
            rec, t = make_scene(sim, spec, objects, seed, subset, i, image_size, out, files)
            records.append(rec)
            total.add(t)
        total.extra = {"pid": os.getpid(), "rss_mb": _rss_mb(), "bullet_s": sim.bullet_seconds}
        return records, total
    except GraspmeError as e:
        raise GraspmeError(str(e)) from None


def _injected_fault(index: int) -> None:
    """Fault injection for the reliability tests: GRASPME_CRASH_ONCE=<index>:<marker file> makes
    the worker process that reaches scene <index> die, once (the marker records that it did);
    GRASPME_SCENE_DELAY=<s> makes each scene take s seconds longer (the bytes are the same)."""
    delay = os.environ.get("GRASPME_SCENE_DELAY")  # seconds: keeps a short test run going
    if delay:
        time.sleep(float(delay))
    spec = os.environ.get("GRASPME_CRASH_ONCE")
    if spec:
        at, marker = spec.split(":", 1)
        if int(at) == index and not Path(marker).exists():
            Path(marker).write_text("crashed")
            os._exit(3)


def _rss_mb() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


# -- the driver side --------------------------------------------------------------------------


def dataset_identity(req: Request) -> dict:
    spec = get_split(req.split)
    return {
        "format": "graspme-bench dataset", "format_version": 1,
        "benchmark_version": spec.benchmark_version, "split": spec.name, "seed": req.seed,
        "image_size": req.image_size or spec.image_size, "renderer": req.renderer,
        "split_spec_sha256": spec.digest,
        "object_defs_sha256": {d.name: d.digest for d in split_objects(spec)},
        "num_keypoints": spec.num_keypoints, "oks_sigma": spec.oks_sigma,
        "depth_scale_mm": DEPTH_SCALE_MM, "package_version": __version__,
        "pybullet_version": version("pybullet"), "numpy_version": version("numpy"),
        "zlib_version": __import__("zlib").ZLIB_RUNTIME_VERSION,
    }


def validate(req: Request) -> None:
    spec = get_split(req.split)
    if req.seed < 0:
        raise GraspmeError(f"--seed must be >= 0, got {req.seed}")
    if req.scenes is not None and req.scenes < 1:
        raise GraspmeError(f"--scenes must be >= 1, got {req.scenes}")
    if req.workers < 1:
        raise GraspmeError(f"--workers must be >= 1, got {req.workers}")
    if req.image_size is not None and not 32 <= req.image_size <= 4096:
        raise GraspmeError(f"--image-size must lie in [32, 4096], got {req.image_size}")
    if req.executor not in ("local", "ray"):
        raise GraspmeError(f"unknown executor {req.executor!r}; known: local, ray")
    if req.renderer not in RENDERERS:
        raise GraspmeError(f"unknown renderer {req.renderer!r}; known: {', '.join(RENDERERS)}")
    known = [s for s, _ in spec.subsets]
    for s in req.subsets:
        if s not in known:
            raise GraspmeError(f"split {spec.name} has no subset {s!r}; it has {', '.join(known)}")
    for s in req.subsets or known:
        if req.scenes is not None and req.scenes > spec.subset_size(s):
            raise GraspmeError(f"--scenes {req.scenes} is more than the {spec.subset_size(s)} scenes "
                               f"of {spec.name}/{s}")


# Planning figures measured here (docs/BENCHMARKS.md): files per 512 px scene, scenes a second a core.
BYTES_PER_SCENE_512 = 76_000
SCENES_PER_SECOND_PER_CORE = 4.2


def plan(scenes: int, workers: int, image_size: int = 512) -> str:
    """'about 3.0 GB and 1 h 7 min on 2 cores' for `scenes` scenes (the figures measured here)."""
    gb = scenes * BYTES_PER_SCENE_512 * (image_size / 512) ** 2 / 1e9
    seconds = scenes / (SCENES_PER_SECOND_PER_CORE * max(workers, 1))
    h, m = divmod(round(seconds / 60), 60)
    size = f"{gb:.1f} GB" if gb >= 0.1 else f"{gb * 1000:.0f} MB"
    return f"about {size} and {f'{h} h {m} min' if h else f'{max(m, 1)} min'} on {workers} core(s) here"


@contextmanager
def dataset_lock(out: Path) -> Iterator[None]:
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(out / ".lock", os.O_CREAT | os.O_RDWR, 0o644)
    except OSError as e:
        raise GraspmeError(f"cannot write to {out}: {e.strerror}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise GraspmeError(f"another graspme-bench generate is writing {out}; wait for it to end") from None
    try:
        yield
    finally:
        try:
            os.unlink(out / ".lock")
        except OSError:
            pass
        os.close(fd)


def _remove_temporaries(out: Path) -> None:
    """Temporary files a killed run left behind (never under a final name)."""
    for p in out.rglob(".*.tmp"):
        p.unlink(missing_ok=True)


def _check_identity(out: Path, ident: dict) -> dict:
    path = out / "dataset.json"
    if path.exists():
        try:
            meta = json.loads(path.read_bytes())
        except (OSError, ValueError):
            raise GraspmeError(f"{path} is not a graspme-bench dataset.json") from None
        for k in IDENTITY:
            if meta.get(k) != ident[k]:
                raise GraspmeError(f"{out} holds a dataset made with {k}={meta.get(k)!r}, not "
                                   f"{ident[k]!r}; choose another --out")
        meta.update({k: v for k, v in ident.items() if k != "subsets"})
        return meta
    if any(out.iterdir()) and not all(p.name == ".lock" for p in out.iterdir()):
        raise GraspmeError(f"{out} is not empty and holds no dataset.json; choose another --out")
    meta = {**ident, "subsets": {}}
    write_bytes_atomic(path, dumps(meta))
    return meta


def _repair(req: Request, subset: str, sdir: Path, have: int, image_size: int,
            log: Callable[[str], None]) -> int:
    """Make again the scenes whose files are missing or differ from the index's digests. An
    unreadable index or annotations file means the whole subset is made again (returns 0)."""
    import pyarrow.parquet as pq

    from graspme_bench.verify import damaged_files

    try:
        rows = pq.read_table(sdir / "scenes.parquet").to_pylist()
        pq.read_table(sdir / "objects.parquet")
        json.loads((sdir / "annotations.json").read_bytes())
        if len(rows) != have:
            raise ValueError("index length")
    except Exception:  # truncated or corrupted merged files: they are rebuilt from scratch
        log(f"{req.split}/{subset}: the index is damaged; making the subset again")
        for name in ("annotations.json", "scenes.parquet", "objects.parquet"):
            (sdir / name).unlink(missing_ok=True)
        return 0
    bad = sorted({i for i, _, _ in damaged_files(sdir, rows)})
    if not bad:
        log(f"{req.split}/{subset}: all {have} scenes match the index")
        return have
    log(f"{req.split}/{subset}: {len(bad)} damaged scene(s), making them again: {bad[:10]}")
    by_index = {r["index"]: r for r in rows}

    def check(indices, result):
        for rec in result[0]:
            r = by_index[rec["index"]]
            if any(rec["scene"][f"{k}_sha256"] != r[f"{k}_sha256"] for k in ("rgb", "depth", "segmentation")):
                raise GraspmeError(f"scene {rec['index']} of {sdir} does not regenerate to the bytes its "
                                   f"index records (another pybullet or platform?); see graspme-bench verify")

    _run(req, subset, [bad[i:i + SHARD_SIZE] for i in range(0, len(bad), SHARD_SIZE)], str(sdir),
         image_size, check, log)
    return have


def _shard_name(indices: list[int]) -> str:
    return f"shard-{indices[0]:06d}-{indices[-1]:06d}.json"


def _covered(shard_dir: Path) -> dict[int, Path]:
    """Scene index -> the shard file that holds its record."""
    out = {}
    if shard_dir.is_dir():
        for p in sorted(shard_dir.glob("shard-*.json")):
            try:
                lo, hi = (int(x) for x in p.stem.split("-")[1:3])
            except ValueError:
                continue
            for i in range(lo, hi + 1):
                out[i] = p
    return out


def generate(req: Request, progress: bool = True, log: Callable[[str], None] = print,
             on_shard: Callable[[list[dict], Timings], None] | None = None) -> dict:
    """Make (or complete) the requested subsets in req.out. Returns dataset.json's content."""
    validate(req)
    if req.renderer == "egl":  # refuse here, clearly, rather than in every worker
        _simulator("egl")
    spec = get_split(req.split)
    objects = split_objects(spec)
    image_size = req.image_size or spec.image_size
    ident = dataset_identity(req)
    subsets = list(req.subsets) or [s for s, _ in spec.subsets]
    with dataset_lock(req.out):
        _remove_temporaries(req.out)
        meta = _check_identity(req.out, ident)
        info = {k: ident[k] for k in ("benchmark_version", "package_version", "split", "seed",
                                      "image_size", "renderer", "pybullet_version", "split_spec_sha256")}
        cats = categories(objects, spec.num_keypoints)
        for subset in subsets:
            n = req.scenes or spec.subset_size(subset)
            sdir = req.out / subset
            have = int(meta["subsets"].get(subset, 0)) if (sdir / "annotations.json").exists() else 0
            if req.repair and have:
                have = _repair(req, subset, sdir, have, image_size, log)
            if have >= n:
                log(f"{spec.name}/{subset}: complete ({have} scenes), nothing to do")
                continue
            shard_dir = sdir / ".shards"
            covered = _covered(shard_dir)
            missing = [i for i in range(have, n) if i not in covered]
            if covered and missing != list(range(have, n)):
                log(f"{spec.name}/{subset}: resuming, {n - have - len(missing)} of {n - have} scenes done")
            # Enough shards to keep every worker busy; the bytes do not depend on the cut.
            size = req.shard_size or max(1, min(SHARD_SIZE, -(-len(missing) // (8 * req.workers))))
            shards = [missing[k:k + size] for k in range(0, len(missing), size)]
            bar = Progress(len(missing), f"{spec.name}/{subset}", enabled=progress)
            shard_dir.mkdir(parents=True, exist_ok=True)

            def finish(indices, result, shard_dir=shard_dir, bar=bar):
                records, timings = result
                write_bytes_atomic(shard_dir / _shard_name(indices), dumps({"records": records}))
                if on_shard:
                    on_shard(records, timings)
                bar.update(len(indices))

            _run(req, subset, shards, str(sdir), image_size, finish, log)
            # Merge: earlier scenes from the merged files, the rest from the shard records,
            # always read back from disk so that a fresh and a resumed run take the same path.
            records = [r for r in read_subset_records(sdir) if r["index"] < have] if have else []
            seen = set()
            for i, path in sorted(_covered(shard_dir).items()):
                if have <= i < n and path not in seen:
                    seen.add(path)
                    records += [r for r in json.loads(path.read_bytes())["records"] if have <= r["index"] < n]
            write_subset(sdir, records, cats, {**info, "subset": subset})
            meta["subsets"][subset] = n
            meta["subsets"] = dict(sorted(meta["subsets"].items()))
            write_bytes_atomic(req.out / "dataset.json", dumps(meta))
            shutil.rmtree(shard_dir, ignore_errors=True)
            log(f"{spec.name}/{subset}: {n} scenes in {sdir}")
        return meta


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


def _run(req: Request, subset: str, shards: list[list[int]], subset_dir: str, image_size: int,
         finish: Callable, log: Callable[[str], None] = print) -> None:
    """Run the shards on pools of worker processes (one pybullet client each). A pool makes at
    most SHARDS_PER_WORKER shards per worker and is then replaced: that bounds a worker's
    memory (Python 3.11's max_tasks_per_child can deadlock, so we recycle by batches). The
    forkserver forks workers from a clean process that has our modules imported: cheap to
    start, and no pybullet state is inherited."""
    if req.executor == "ray":
        return _run_ray(req, subset, shards, subset_dir, image_size, finish)
    ctx = get_context("forkserver")
    ctx.set_forkserver_preload(["graspme_bench.generate", "graspme_bench.pipeline"])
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


def _ray_shard(split, seed, subset, indices, subset_dir, image_size, renderer, return_files):
    """A shard as a Ray task: writes its files where the driver's disk is shared, or returns them."""
    files: dict[str, bytes] | None = {} if return_files else None
    records, timings = run_shard(split, seed, subset, indices, None if return_files else subset_dir,
                                 image_size, renderer, files)
    return records, timings, files


def _run_ray(req: Request, subset: str, shards: list[list[int]], subset_dir: str, image_size: int,
             finish: Callable) -> None:
    """Each shard a Ray task (retried when its worker dies; a worker process, with its pybullet
    client, serves SHARDS_PER_WORKER shards and is then replaced). Completion order does not
    matter: the merge reads the shard records back from disk in index order."""
    try:
        import ray
    except ImportError:
        raise GraspmeError("--executor ray needs Ray: pip install 'graspme-bench[ray]'") from None
    from graspme_bench.io import write_bytes_atomic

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
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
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
