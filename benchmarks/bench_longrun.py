"""Memory over a long run (not a test): `--scenes` scenes at `--size` px with `--workers`
workers; every worker process's resident memory after its first shard and at its last
(workers are replaced every SHARDS_PER_WORKER shards). Prints a JSON line with
`rss_growth_mb` (largest growth within any worker; target < 50) and `rss_peak_mb`.

    python benchmarks/bench_longrun.py --scenes 10000 --size 64 --workers 2
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_generate import rss_summary, timed_run  # noqa: E402

from graspme_bench.generate.executors import SHARDS_PER_WORKER  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", default="part")
    ap.add_argument("--scenes", type=int, default=10000)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        _, _, extras = timed_run(Path(tmp) / "long", args.scenes, args.workers, args.size,
                                 args.split, "train")
        wall = time.perf_counter() - t
    nproc, growth, peak = rss_summary(extras)
    print(f"{args.scenes} scenes at {args.size} px, {args.workers} workers, {wall:.0f} s: "
          f"{nproc} worker processes ({SHARDS_PER_WORKER} shards each), peak RSS {peak:.0f} MB, "
          f"largest growth within a worker {growth:.1f} MB")
    print(json.dumps({"scenes": args.scenes, "image_size": args.size, "workers": args.workers,
                      "seconds": round(wall, 1), "worker_processes": nproc,
                      "rss_growth_mb": round(growth, 1), "rss_peak_mb": round(peak, 1)}))


if __name__ == "__main__":
    main()
