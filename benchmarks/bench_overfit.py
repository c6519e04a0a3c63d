"""The fitting check of the reference Mask R-CNN (not a test): can the recipe memorise a
handful of scenes? Trains on the first --scenes train scenes of each split at --image-size px
and scores the model on those same scenes (class-agnostic, as the M configs).

    python benchmarks/bench_overfit.py [--splits simple part] [--scenes 8] [--iterations 1400]
        [--config R50-S-M-40] [--lr 0.0003] [--warmup 100] [--roi-samples 16] [--batch-size 2]
        [--backbone-norm batch|group] [--keypoint-head 4x256] [--optimizer adamw|sgd]
        [--anchors scaled|default] [--keypoint-box-scale 2] [--image-size 128] [--root DIR]

The defaults are the best recipe measured so far (docs/TRAINING.md): the Table I config's
model with a 4 x 256 keypoint head, AdamW at 0.0003, the RPN's anchors scaled to the image
size, the keypoint head's window twice the box; `--optimizer sgd --lr 0.01 --anchors default
--keypoint-head 8x512 --keypoint-box-scale 1` is the paper's model with the from-scratch lr.

Targets on the memorised scenes (issue 29), each split in under 30 minutes on 2 cores:
AP_bb >= 90, AP_segm >= 80, AP_kp_sym >= 60, IoU_clip >= 60, mDist <= 5 px. One JSON line per
split as it finishes; the last line is the JSON list of the rows: split, ap_bb, ap_segm, ap_kp,
ap_kp_sym, ap_manifold, iou_clip, mdist, iterations, seconds (training), and the recipe.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from graspme_bench.baselines.maskrcnn.config import get_config
from graspme_bench.generate import Request, generate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--splits", nargs="+", default=["simple", "part"])
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--image-size", type=int, default=128)
    ap.add_argument("--iterations", type=int, default=1400)
    ap.add_argument("--config", default=None, help="default: R50-S-M-40 for simple, R50-P-M-40 otherwise")
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--warmup", type=int, default=100)
    ap.add_argument("--roi-samples", type=int, default=16)
    ap.add_argument("--batch-size", type=int, default=2)
    ap.add_argument("--backbone-norm", default="batch", choices=["batch", "group"])
    ap.add_argument("--keypoint-head", default="4x256", help="COUNTxCHANNELS (Table I: 8x512)")
    ap.add_argument("--optimizer", default="adamw", choices=["sgd", "adamw"])
    ap.add_argument("--anchors", default="scaled", choices=["default", "scaled"],
                    help="the RPN's anchor sizes: torchvision's (32-512) or scaled to --image-size")
    ap.add_argument("--keypoint-box-scale", type=float, default=2.0,
                    help="the keypoint head's window as a multiple of the box (1: torchvision's)")
    ap.add_argument("--root", type=Path, default=None, help="keep the scenes and runs here")
    args = ap.parse_args()
    from graspme_bench.baselines.maskrcnn.plugin import parse_head
    from graspme_bench.baselines.maskrcnn.predict import predict
    from graspme_bench.baselines.maskrcnn.train import train
    from graspme_bench.score.api import score_records

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = args.root or Path(tmp)
        for split in args.splits:
            data = root / f"{split}-{args.scenes}"
            generate(Request(split=split, seed=0, subsets=("train",), scenes=args.scenes, workers=2, out=data,
                             image_size=args.image_size), progress=False, log=lambda m: None)
            name = args.config or ("R50-S-M-40" if split == "simple" else "R50-P-M-40")
            cfg = get_config(name).with_overrides(
                iterations=args.iterations, image_size=args.image_size, batch_size=args.batch_size,
                lr=args.lr, warmup_iterations=args.warmup, box_batch_size_per_image=args.roi_samples,
                checkpoint_every=args.iterations, backbone_norm=args.backbone_norm,
                keypoint_head=parse_head(args.keypoint_head), optimizer=args.optimizer,
                keypoint_box_scale=args.keypoint_box_scale)
            if args.anchors == "scaled":
                cfg = cfg.with_overrides(anchor_sizes=cfg.scaled_anchors())
            t0 = time.perf_counter()
            final = train(cfg, data, root / f"run-{split}", log=lambda m: print(m, flush=True))
            seconds = time.perf_counter() - t0
            preds = predict(final, data / "train", max_detections=20, proposals=200)
            m = score_records(preds, data=data / "train", class_agnostic=True)["metrics"]
            row = {"split": split, "ap_bb": m["AP_bb"], "ap_segm": m["AP_segm"], "ap_kp": m["AP_kp"],
                   "ap_kp_sym": m["AP_kp_sym"], "ap_manifold": m["AP_manifold"], "iou_clip": m["IoU_clip"],
                   "mdist": m["mDist"], "iterations": args.iterations, "seconds": round(seconds, 1),
                   "recipe": {k: v for k, v in cfg.to_dict().items()
                              if k in ("name", "lr", "warmup_iterations", "batch_size", "image_size",
                                       "box_batch_size_per_image", "backbone_norm", "keypoint_head",
                                       "optimizer", "anchor_sizes", "keypoint_box_scale")}}
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
