"""The worker side of generation: a process that makes shards of scenes with one pybullet
client it keeps. generate, lock and verify all make scenes through `run_shard`, so a scene has
one way to be made, wherever and whenever it is."""

from __future__ import annotations

import os
import time
from multiprocessing.util import Finalize
from pathlib import Path

from graspme_bench.errors import GraspmeError
from graspme_bench.generate.scene import Timings, make_scene
from graspme_bench.specs.registry import get_split, split_objects

_WORKER: dict = {}


def environment() -> dict:
    """What the bytes could depend on, here (docs/RELIABILITY.md): the libraries whose code makes
    them, and the CPU (the byte path is made not to depend on it: docs/FORMAT.md, "Floats")."""
    import platform
    import zlib
    from importlib.metadata import version

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    except OSError:
        pass
    return {"pybullet_version": version("pybullet"), "numpy_version": version("numpy"),
            "scipy_version": version("scipy"), "zlib_version": zlib.ZLIB_RUNTIME_VERSION,
            "machine": platform.machine(), "cpu": cpu}


def _simulator(renderer: str = "tiny"):
    from graspme_bench.sim.bullet import quiet
    from graspme_bench.sim.physics import Simulator

    # One client per renderer and process, kept: pybullet's EGL plugin crashes when it is loaded
    # again in a process that disconnected an EGL client before.
    key = f"sim-{renderer}"
    if key not in _WORKER:
        _WORKER[key] = sim = Simulator(renderer=renderer)

        def close_quietly():  # the EGL plugin prints when it is unloaded
            with quiet():
                sim.close()

        # Closed at exit, which also removes its mesh folder: multiprocessing's finalizers run
        # at the main process's exit (atexit) and in a pool's worker, which leaves by os._exit.
        Finalize(sim, close_quietly, exitpriority=10)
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


def _ray_shard(split, seed, subset, indices, subset_dir, image_size, renderer, return_files):
    """A shard as a Ray task: writes its files where the driver's disk is shared, or returns them."""
    files: dict[str, bytes] | None = {} if return_files else None
    records, timings = run_shard(split, seed, subset, indices, None if return_files else subset_dir,
                                 image_size, renderer, files)
    return records, timings, files
