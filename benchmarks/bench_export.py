"""Export speed (not a test): seconds per 1,000 scenes of each export beside the generation of
the same scenes, one process each.

    python benchmarks/bench_export.py --data data/part [--subset test] [--gen-scenes 100]

DATA is a dataset folder with a generated subset (e.g. 4,000 scenes of part/test). Each export
runs over all of it; generation is timed on the first --gen-scenes scenes of the same split and
subset, in one worker (512 px), and scaled. Prints one JSON line per export with its
seconds_per_1000 and export_over_generation (target < 0.1), then the generation rate.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from graspme_bench.export.parquet_export import export_parquet
from graspme_bench.export.yolo import export_yolo_pose, export_yolo_seg
from graspme_bench.generate import Request, generate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--subset", default="test")
    ap.add_argument("--gen-scenes", type=int, default=100)
    args = ap.parse_args()
    meta = json.loads((args.data / "dataset.json").read_bytes())
    n = meta["subsets"][args.subset]
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        generate(Request(split=meta["split"], seed=meta["seed"], subsets=(args.subset,),
                         scenes=args.gen_scenes,
                         workers=1, out=Path(tmp) / "gen"), progress=False, log=lambda m: None)
        gen_per_1000 = (time.perf_counter() - t) / args.gen_scenes * 1000
        # only the timed subset: a dataset folder holding just it
        one = Path(tmp) / "one"
        one.mkdir()
        (one / args.subset).symlink_to((args.data / args.subset).resolve(), target_is_directory=True)
        (one / "dataset.json").write_text(json.dumps({**meta, "subsets": {args.subset: n}}))
        for name, fn in (("yolo-pose", export_yolo_pose), ("yolo-seg", export_yolo_seg),
                         ("parquet", export_parquet)):
            out = Path(tmp) / name
            t = time.perf_counter()
            fn(one, out)
            s = time.perf_counter() - t
            shutil.rmtree(out)
            print(json.dumps({"export": name, "split": meta["split"], "scenes": n,
                              "seconds": round(s, 1), "seconds_per_1000": round(s / n * 1000, 1),
                              "export_over_generation": round(s / n * 1000 / gen_per_1000, 3)}), flush=True)
    print(json.dumps({"generation_seconds_per_1000_one_worker": round(gen_per_1000, 1),
                      "gen_scenes": args.gen_scenes}))


if __name__ == "__main__":
    main()
