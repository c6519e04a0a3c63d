"""Speed of the Mask R-CNN baseline (not a test; needs the [baseline] extra).

    python benchmarks/bench_baseline.py --data data/part [--device cpu] [--iterations 6]
        [--checkpoint RUN/model_final.pt --max-detections 100] [--image-size 512] [--roi-samples 128]

Inference frames/s, batch 1 (the paper: 11.5 fps on a GTX 1080 Ti), of an untrained R50 model
at --image-size, or of a trained --checkpoint at its own size (an untrained RPN hands the most
detections to the mask and keypoint heads, whose cost grows with them); and training images/s
(batch 2) at --image-size with --roi-samples per image. The last line is one JSON object.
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
    ap.add_argument("--checkpoint", type=Path, default=None)
    ap.add_argument("--max-detections", type=int, default=100)
    ap.add_argument("--image-size", type=int, default=512)
    ap.add_argument("--roi-samples", type=int, default=128)
    args = ap.parse_args()
    ds = GraspmeDataset(args.data, class_agnostic=True)
    cfg = get_config("R50-P-M-40").with_overrides(image_size=args.image_size,
                                                  box_batch_size_per_image=args.roi_samples)
    if args.checkpoint:
        from graspme_bench.baselines.maskrcnn.predict import load_model

        model, mcfg, _ = load_model(args.checkpoint, args.device)
        size = mcfg.image_size
    else:
        model = build_model(cfg, num_classes=2, num_keypoints=ds.num_keypoints).to(args.device).eval()
        size = args.image_size
    model.roi_heads.detections_per_img = args.max_detections
    with torch.no_grad():
        model([ds[0][0].to(args.device)])  # warm up
        t = time.perf_counter()
        for i in range(args.frames):
            model([ds[i % len(ds)][0].to(args.device)])
        fps = args.frames / (time.perf_counter() - t)
    print(f"inference, {size} px, batch 1, {args.device}: {fps:.2f} frames/s")
    if args.iterations == 0:
        print(json.dumps({"inference_fps": round(fps, 3), "inference_px": size,
                          "trained": bool(args.checkpoint), "max_detections": args.max_detections,
                          "device": args.device, "threads": torch.get_num_threads()}))
        return

    def run(iterations: int) -> float:
        c = cfg.with_overrides(iterations=iterations, batch_size=2, checkpoint_every=10**6)
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            train(c, args.data, Path(tmp), device=args.device, log=lambda m: None)
            return time.perf_counter() - t

    # the difference of two runs leaves out building, the first iteration and saving
    per_it = (run(args.iterations + 1) - run(1)) / args.iterations
    print(f"training, {args.image_size} px, batch 2, {args.roi_samples} ROI samples, {args.device}: "
          f"{per_it:.2f} s/iteration, {2 / per_it:.2f} images/s")
    print(json.dumps({"inference_fps": round(fps, 3), "inference_px": size, "trained": bool(args.checkpoint),
                      "max_detections": args.max_detections, "train_px": args.image_size,
                      "roi_samples": args.roi_samples, "train_images_per_s": round(2 / per_it, 3),
                      "train_s_per_iteration_batch2": round(per_it, 2), "device": args.device,
                      "threads": torch.get_num_threads(), "cpus": os.cpu_count()}))


if __name__ == "__main__":
    main()
