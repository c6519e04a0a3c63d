"""Generation speed and memory (not a test; prints ratios measured in one run).

    python benchmarks/bench_generate.py [--scenes 80] [--rss-scenes 2000]

1. `--scenes` scenes of Part/test at 512 x 512 with one worker, through the real driver
   (worker pool, shards, files, merge): time per scene split into pybullet physics, our scene
   sampling and mesh building, rendering, annotation, encoding and writing;
   `overhead_ratio` = whole pipeline time / (pybullet physics + rendering) of the same scenes;
   `render_share` = rendering time / whole pipeline time (how close generation runs to the
   renderer's pace).
2. The same scenes with 2 worker processes: `speedup_2_workers` = time(1) / time(2).
3. `--rss-scenes` scenes (at `--rss-size` px, to keep it short) with one worker: every worker
   process's resident memory after its first shard and at its last (workers are recycled);
   `rss_growth_mb` is the largest growth of any worker.
4. Where available, the same scenes with `--renderer egl` (1 worker) and with `--executor ray`
   (2 workers): `egl_speedup` = time(tiny) / time(egl), `ray_over_local` = throughput of ray /
   throughput of the local pool at 2 workers; `scaling_per_core` = speedup_2_workers / 2; and
   `full_benchmark_hours`: 128,000 scenes at the 2-worker rate.
The last line is one JSON object with the figures. Targets: overhead_ratio <= 1.15,
render_share >= 0.60,
speedup_2_workers >= 1.8 on 2 cores, rss_growth_mb < 50, ray_over_local >= 0.9,
scaling_per_core >= 0.9.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from graspme_bench.generate import Request, generate
from graspme_bench.generate.executors import SHARDS_PER_WORKER
from graspme_bench.generate.scene import Timings


def timed_run(out: Path, scenes: int, workers: int, size: int, split: str, subset: str = "test",
              **request):
    total, extras = Timings(), []

    def on_shard(records, tm):
        total.add(tm)
        extras.append(tm.extra)

    t = time.perf_counter()
    generate(Request(split=split, seed=0, subsets=(subset,), scenes=scenes, workers=workers, out=out,
                     image_size=size, **request), progress=False, log=lambda m: None, on_shard=on_shard)
    return time.perf_counter() - t, total, extras


def rss_summary(extras: list[dict]) -> tuple[int, float, float]:
    """(worker processes, largest RSS growth within one, peak RSS) from the shards' reports:
    each worker's first shard is its baseline."""
    per_pid: dict[int, list[float]] = {}
    for e in extras:
        per_pid.setdefault(e["pid"], []).append(e["rss_mb"])
    return (len(per_pid), max(max(v) - v[0] for v in per_pid.values()),
            max(max(v) for v in per_pid.values()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", default="part")
    ap.add_argument("--scenes", type=int, default=80)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--rss-scenes", type=int, default=2000)
    ap.add_argument("--rss-size", type=int, default=128)
    ap.add_argument("--no-extras", action="store_true", help="Skip the EGL and Ray measurements.")
    args = ap.parse_args()
    n = args.scenes
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        timed_run(tmp / "warm", 2, 1, args.size, args.split, "val")  # start the forkserver
        wall1, t, extras = timed_run(tmp / "w1", n, 1, args.size, args.split)
        # bullet_s is cumulative per worker process: take each process's last value
        last = {}
        for e in extras:
            last[e["pid"]] = e["bullet_s"]
        bullet = sum(last.values())
        ms = lambda x: 1000 * x / n  # noqa: E731
        print(f"{n} scenes of {args.split}/test at {args.size} px, 1 worker: {wall1:.1f} s, "
              f"{n / wall1:.2f} scenes/s")
        print(f"  per scene (ms): pybullet physics {ms(bullet):.1f}, sampling + meshes "
              f"{ms(t.physics - bullet):.1f}, render {ms(t.render):.1f}, annotate {ms(t.annotate):.1f},"
              f" encode {ms(t.encode):.1f}, write {ms(t.write):.1f}, process start + driver + merge "
              f"{ms(wall1 - t.physics - t.render - t.annotate - t.encode - t.write):.1f}")
        overhead = wall1 / (bullet + t.render)
        render_share = t.render / wall1
        print(f"  overhead_ratio (whole / (physics + render)) = {overhead:.3f}, "
              f"render_share (render / whole) = {render_share:.3f}")

        wall2, _, _ = timed_run(tmp / "w2", n, 2, args.size, args.split)
        speedup = wall1 / wall2
        print(f"2 workers: {wall2:.1f} s, speedup {speedup:.2f} (on {os.cpu_count()} cores)")

        extra: dict = {}
        if not args.no_extras:
            extra = _extras(tmp, n, args, wall1, wall2)

        t0 = time.perf_counter()
        _, _, extras = timed_run(tmp / "rss", args.rss_scenes, 1, args.rss_size, args.split, "train")
        nproc, growth, peak = rss_summary(extras)
        print(f"{args.rss_scenes} scenes at {args.rss_size} px, 1 worker ({time.perf_counter() - t0:.0f} s):"
              f" {nproc} worker processes ({SHARDS_PER_WORKER} shards each), peak RSS "
              f"{peak:.0f} MB, largest growth within a worker {growth:.1f} MB")
    print(json.dumps({
        "scenes_per_s": round(n / wall1, 3), "speedup_2_workers": round(speedup, 3),
        "overhead_ratio": round(overhead, 3), "render_share": round(render_share, 3),
        "physics_ms": round(ms(bullet), 1), "render_ms": round(ms(t.render), 1),
        "rss_growth_mb": round(growth, 1),
        "rss_peak_mb": round(peak, 1), "rss_scenes": args.rss_scenes, "image_size": args.size,
        "scenes": n, "cpus": os.cpu_count(), "scaling_per_core": round(speedup / 2, 3),
        "full_benchmark_hours": round(128000 / (n / wall2) / 3600, 2), **extra,
    }))


def _extras(tmp: Path, n: int, args, wall1: float, wall2: float) -> dict:
    out = {}
    try:
        from graspme_bench.generate.worker import _simulator

        _simulator("egl")
        wall_egl, _, _ = timed_run(tmp / "egl", n, 1, args.size, args.split, renderer="egl")
        out["egl_speedup"] = round(wall1 / wall_egl, 3)
        print(f"EGL renderer, 1 worker: {wall_egl:.1f} s, {wall1 / wall_egl:.2f}x TinyRenderer's pipeline")
    except Exception as e:  # no EGL here
        print(f"EGL renderer: not measured ({e})")
    try:
        import ray

        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="warning")
        timed_run(tmp / "ray-warm", 4, 2, args.size, args.split, "val", executor="ray")
        wall_ray, _, _ = timed_run(tmp / "ray", n, 2, args.size, args.split, executor="ray")
        ray.shutdown()
        out["ray_over_local"] = round(wall2 / wall_ray, 3)
        print(f"Ray executor, 2 workers: {wall_ray:.1f} s; ray / local throughput {wall2 / wall_ray:.2f}")
    except ImportError:
        print("Ray executor: not measured (ray is not installed)")
    return out


if __name__ == "__main__":
    main()
