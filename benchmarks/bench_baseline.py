"""Speed of the Mask R-CNN baseline (not a test; needs the [baseline] extra).

    python benchmarks/bench_baseline.py --data data/part [--device cpu] [--iterations 6]

Inference frames/s at 512 x 512, batch 1 (the paper: 11.5 fps on a GTX 1080 Ti) and training
images/s (batch 2), of an untrained R50 model. The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import torch

from graspme_bench.baselines.maskrcnn.config import get_config
from graspme_bench.baselines.maskrcnn.model import build_model
from graspme_bench.baselines.maskrcnn.train import train
from graspme_bench.torch_data import GraspmeDataset


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="A subset folder (512 px scenes).")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--iterations", type=int, default=6)
    args = ap.parse_args()
    ds = GraspmeDataset(args.data, class_agnostic=True)
    cfg = get_config("R50-P-M-40")
    model = build_model(cfg, num_classes=2, num_keypoints=ds.num_keypoints).to(args.device).eval()
    with torch.no_grad():
        model([ds[0][0].to(args.device)])  # warm up
        t = time.perf_counter()
        for i in range(args.frames):
            model([ds[i % len(ds)][0].to(args.device)])
        fps = args.frames / (time.perf_counter() - t)
    print(f"inference, 512 px, batch 1, {args.device}: {fps:.2f} frames/s")
    def run(iterations: int) -> float:
        c = cfg.with_overrides(iterations=iterations, batch_size=2, checkpoint_every=10**6)
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            train(c, args.data, Path(tmp), device=args.device, log=lambda m: None)
            return time.perf_counter() - t

    # the difference of two runs leaves out building, the first iteration and saving
    per_it = (run(args.iterations + 1) - run(1)) / args.iterations
    print(f"training, 512 px, batch 2, {args.device}: {per_it:.2f} s/iteration, {2 / per_it:.2f} images/s")
    print(json.dumps({"inference_fps": round(fps, 3), "train_images_per_s": round(2 / per_it, 3),
                      "train_s_per_iteration_batch2": round(per_it, 2), "device": args.device,
                      "threads": torch.get_num_threads(), "cpus": os.cpu_count()}))


if __name__ == "__main__":
    main()
