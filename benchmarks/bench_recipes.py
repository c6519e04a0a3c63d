"""From-scratch recipes compared at a fixed CPU budget on held-out scenes (not a test).

    python benchmarks/bench_recipes.py --data data/part --val data/curve-part/val \\
        [--minutes 10] [--image-size 128] [--recipes sgd-bn-4x256 adamw-bn-4x256 ...] [--root DIR]

Each recipe starts from R50-P-M-cpu (or R50-S-M-cpu for a Simple --data) and changes one
thing or two: the backbone (ResNet-18/34 instead of 50), its normalisation, the keypoint head,
the optimizer, the anchors. `--probe-only` prints each recipe's speed (iterations a second) and
trains nothing.
Each gets the same wall time: a 12-iteration probe measures its speed, and it trains for the
iterations that fit --minutes (its lr divided by 10 at three quarters of them, as the CPU
configs), on the train subset of --data; it is then run on --val (each image normalised by its
own statistics, the rule of `--norm-stats auto` for 2-image batches) and scored class-agnostic.
One JSON line per recipe; the last line is the list.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

# name -> overrides of the CPU config (the first is that config itself, at --image-size)
# ("anchors": "scaled": the RPN's anchor sizes scaled to the image size, MaskRCNNConfig.scaled_anchors)
RECIPES = {
    "sgd-bn-4x256": {},  # R50-P-M-cpu itself
    "sgd-gn-4x256": {"backbone_norm": "group"},
    "sgd-bn-8x512": {"keypoint_head": (512,) * 8},
    "adamw-bn-4x256": {"optimizer": "adamw", "lr": 3e-4},
    "adamw-bn-4x256-anchors": {"optimizer": "adamw", "lr": 3e-4, "anchors": "scaled"},
    # lighter backbones torchvision builds without downloaded weights (metric 1.4's reference entries)
    "r18-sgd-bn-4x256": {"backbone": "resnet18"},
    "r34-sgd-bn-4x256": {"backbone": "resnet34"},
    "r18-adamw-bn-4x256": {"backbone": "resnet18", "optimizer": "adamw", "lr": 3e-4},
}
KEYS = ("AP_manifold", "AP_bb", "AP_segm", "AP_kp", "AP_kp_sym", "IoU_clip", "mDist", "mDist_paper",
        "matched")
PROBE = 12


def probe_rate(train, cfg, data: Path, folder: Path) -> float:
    """Iterations a second of `cfg`, past its first ones: PROBE // 2 iterations, then the
    rest resumed and timed."""
    shutil.rmtree(folder, ignore_errors=True)
    train(cfg, data, folder, log=lambda m: None, stop_after=PROBE // 2)
    t0 = time.perf_counter()
    train(cfg, data, folder, log=lambda m: None, stop_after=PROBE)
    rate = (PROBE - PROBE // 2) / (time.perf_counter() - t0)
    shutil.rmtree(folder)
    return rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="a dataset folder with a train subset")
    ap.add_argument("--val", type=Path, required=True, help="a held-out subset folder (val)")
    ap.add_argument("--minutes", type=float, default=10.0, help="training wall time of each recipe")
    ap.add_argument("--iterations", type=int, default=None,
                    help="train each recipe this many iterations instead (no probe): for recipes of "
                         "the same cost an iteration, on a machine whose load changes")
    ap.add_argument("--image-size", type=int, default=128)
    ap.add_argument("--recipes", nargs="+", default=list(RECIPES), choices=list(RECIPES))
    ap.add_argument("--max-detections", type=int, default=10)
    ap.add_argument("--root", type=Path, default=None, help="keep the runs here")
    ap.add_argument("--probe-only", action="store_true", help="only measure each recipe's speed")
    args = ap.parse_args()
    from graspme_bench.baselines.maskrcnn.config import get_config
    from graspme_bench.baselines.maskrcnn.predict import predict
    from graspme_bench.baselines.maskrcnn.train import train
    from graspme_bench.score.api import score_records

    base = get_config("R50-S-M-cpu" if "simple" in args.data.name else "R50-P-M-cpu")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = args.root or Path(tmp)
        for name in args.recipes:
            over = {"image_size": args.image_size, **RECIPES[name]}
            if over.pop("anchors", None) == "scaled":
                over["anchor_sizes"] = base.with_overrides(image_size=args.image_size).scaled_anchors()
            if args.probe_only:
                rate = probe_rate(train, base.with_overrides(**over, warmup_iterations=0), args.data,
                                  root / f"{name}-probe")
                rows.append({"recipe": name, "image_size": args.image_size, "it_per_s": round(rate, 3)})
                print(json.dumps(rows[-1]), flush=True)
                continue
            iterations = args.iterations or max(20, int(args.minutes * 60 * probe_rate(
                train, base.with_overrides(**over, warmup_iterations=0), args.data, root / f"{name}-probe")))
            cfg = base.with_overrides(**over, iterations=iterations,
                                      warmup_iterations=min(base.warmup_iterations, iterations // 10),
                                      checkpoint_every=max(1, iterations // 4))
            shutil.rmtree(root / name, ignore_errors=True)  # a fresh run: the budget is the point
            t0 = time.perf_counter()
            final = train(cfg, args.data, root / name, log=lambda m: print(m, flush=True))
            seconds = time.perf_counter() - t0
            preds = predict(final, args.val, max_detections=args.max_detections, proposals=200, batch_size=1)
            m = score_records(preds, data=args.val, class_agnostic=True)["metrics"]
            rows.append({"recipe": name, "iterations": iterations, "seconds": round(seconds, 1),
                         "it_per_s": round(iterations / seconds, 3), **{k: m[k] for k in KEYS}})
            print(json.dumps(rows[-1]), flush=True)
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
