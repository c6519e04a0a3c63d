"""Clearing the table (`graspme-bench clutter`): the docs' table (docs/BENCHMARKS.md) and its time.

    python benchmarks/bench_clutter.py --data data [--scenes 50] [--workers 2] [--splits complex part]
        [--also "ultralytics weights=runs/pose/train/weights/best.pt image_size=256"] [--out DIR]

Runs the oracle, axis and random baselines (and each --also plugin with its options) on the first
N test scenes of each split under DATA (<split>/test), prints one Markdown row per run (GSR, DR and
attempts per object with their 95 % intervals over scenes, how the scenes ended, the wall time)
and the oracle's time on Complex against the target (10 minutes for 50 scenes on 2 cores). With
--out, each report is written there as <split>-<plugin>.json."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from graspme_bench.grasp.clutter import clutter

TARGET_S = 600.0  # 50 Complex scenes with the oracle, 2 cores


def _plugin(spec: str) -> tuple[str, dict]:
    name, *pairs = spec.split()
    options = {}
    for p in pairs:
        k, _, v = p.partition("=")
        options[k] = Path(v) if k in ("weights", "seg_weights", "checkpoint") else \
            (int(v) if v.isdigit() else v)
    return name, options


def _cell(f: dict, key: str, scale: float = 100.0, digits: int = 1) -> str:
    v, ci = f.get(key), f.get(f"{key}_ci95")
    if v is None:
        return "–"
    return f"{scale * v:.{digits}f} ({scale * ci[0]:.{digits}f}-{scale * ci[1]:.{digits}f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--scenes", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--splits", nargs="+", default=["complex", "part"])
    ap.add_argument("--also", action="append", default=[], help='"PLUGIN key=value ..."')
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    runs = [("oracle", {}), ("axis", {}), ("random", {})] + [_plugin(s) for s in args.also]
    print("| split | method | scenes | objects | attempts | GSR % | DR % | attempts per object | "
          "ended: clear / failures / attempts / nothing | wall s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    times = {}
    for split in args.splits:
        for name, options in runs:
            t0 = time.perf_counter()
            r = clutter(name, args.data / split / "test", scenes=args.scenes, options=options,
                        workers=args.workers, log=lambda m: None)
            wall = time.perf_counter() - t0
            times[(split, name)] = wall
            if args.out:
                args.out.mkdir(parents=True, exist_ok=True)
                (args.out / f"{split}-{name}.json").write_text(json.dumps(r, indent=1))
            o, s = r["overall"], r["overall"]["stops"]
            ended = f"{s['clear']} / {s['failures']} / {s['attempts']} / {s['nothing predicted']}"
            print(f"| {split} | {name} | {len(r['scenes'])} | {o['objects']} | {o['attempts']} | "
                  f"{_cell(o, 'gsr')} | {_cell(o, 'dr')} | {_cell(o, 'attempts_per_object', 1.0, 2)} | "
                  f"{ended} | {wall:.0f} |", flush=True)
    if ("complex", "oracle") in times:
        t = times[("complex", "oracle")] * 50 / args.scenes
        print(f"\noracle, 50 Complex scenes, {args.workers} workers: {t:.0f} s, {t / TARGET_S:.2f} of the "
              f"{TARGET_S:.0f} s target")


if __name__ == "__main__":
    main()
