"""grasp-eval figures (not a test): time per grasp trial and the success of ground-truth
manifolds (the ceiling) against random points in the box (the floor), per split.

    python benchmarks/bench_grasp.py --root DIR [--scenes 100] [--grasps 3] [--approach top] [--workers 1]

DIR holds `<split>/test` subsets made by `graspme-bench generate --split S --subset test`
(the first --scenes scenes are used). The ground truth is used as the predictions, so only the
ground-truth and random methods are run. One JSON line per split: seconds per simulated trial
(wall time x workers), trials, and success with its 95 % interval (over objects) and the
collision fraction for each.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from graspme_bench.baselines.oracle import plugin as oracle
from graspme_bench.dataset.layout import scene_index
from graspme_bench.grasp.evaluate import grasp_eval


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", type=Path, required=True)
    ap.add_argument("--splits", nargs="+", default=["simple", "complex", "part", "unseen"])
    ap.add_argument("--scenes", type=int, default=100)
    ap.add_argument("--grasps", type=int, default=3)
    ap.add_argument("--approach", default="top", choices=["camera", "top"])
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    for split in args.splits:
        sdir = args.root / split / "test"
        with tempfile.TemporaryDirectory() as tmp:
            preds = Path(tmp) / "oracle.json"
            gt = [p for p in oracle.predict(sdir, {}) if scene_index(p["image_id"]) < args.scenes]
            preds.write_text(json.dumps(gt))
            t = time.perf_counter()
            r = grasp_eval(preds, sdir, grasps_per_object=args.grasps, scenes=args.scenes,
                           approach=args.approach, methods=("ground_truth", "random"), workers=args.workers,
                           log=lambda m: None)
            seconds = time.perf_counter() - t
        simulated = sum(1 for x in r["trials"] if not x.get("no_surface"))
        row = {"split": split, "scenes": args.scenes, "approach": args.approach,
               "objects": r["ground_truth"]["matched"], "trials": len(r["trials"]),
               "seconds_per_trial": round(seconds * args.workers / max(simulated, 1), 4)}
        for m, res in r["methods"].items():
            o = res["overall"]
            row[m] = {"success": o["success"], "ci95": o["ci95"], "collided": o["collided"],
                      "per_category": {c: v["success"] for c, v in res["per_category"].items()}}
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
