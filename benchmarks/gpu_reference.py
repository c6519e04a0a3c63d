"""One command for a GPU: the reference Mask R-CNN generated, trained, run and scored within a
wall-time budget (issue 29), on a machine with one CUDA GPU and 16 cores.

    python benchmarks/gpu_reference.py [--split part] [--minutes 9] [--out runs/gpu-reference]

1. generates the first --train-scenes official train scenes and the official test subset with
   every core (TinyRenderer, 512 px: the official bytes; what is on disk already is kept);
2. probes the training and inference speed (a few iterations, a few test images);
3. trains --config (the paper's Table I, lr and warm-up for from-scratch training) with bfloat16
   autocast for the iterations that fit the time left, DataLoader workers decoding ahead;
4. runs it on the test subset and scores it (class-agnostic, as the M configs);
5. writes OUT/entry.json (a leaderboard entry with its timings: scenes/s, it/s, images/s),
   OUT/timings.json and OUT/predictions.json. `leaderboard check` validates a copy of the entry
   under leaderboard/entries/.

The same script runs on a CPU at tiny sizes (tests/test_gpu_reference.py):
    python benchmarks/gpu_reference.py --device cpu --minutes 2 --train-scenes 4 --test-scenes 3 \\
        --image-size 64 --batch-size 2 --roi-samples 16 --keypoint-head 2x64 --out /tmp/ref
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from graspme_bench.generate import Request, generate
from graspme_bench.io import dumps, write_bytes_atomic, write_json_atomic


def _args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", default="part", choices=["simple", "complex", "part"])
    ap.add_argument("--minutes", type=float, default=9.0, help="the whole run's wall-time budget")
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="generation and loader processes")
    ap.add_argument("--train-scenes", type=int, default=3000)
    ap.add_argument("--test-scenes", type=int, default=None, help="default: the official test subset")
    ap.add_argument("--image-size", type=int, default=None, help="default: the split's (512), official")
    ap.add_argument("--config", default=None, help="default: R50-{S,C,P}-M-40 of the split")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--lr", type=float, default=0.02)
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--roi-samples", type=int, default=128)
    ap.add_argument("--keypoint-head", default=None, help="COUNTxCHANNELS (default: the config's 8x512)")
    ap.add_argument("--max-detections", type=int, default=20)
    ap.add_argument("--data", type=Path, default=Path("data"), help="dataset folders live under here")
    ap.add_argument("--out", type=Path, default=Path("runs/gpu-reference"))
    return ap.parse_args()


def main() -> None:  # noqa: C901 - one straight script of timed steps
    a = _args()
    import torch

    from graspme_bench.baselines.maskrcnn.config import get_config
    from graspme_bench.baselines.maskrcnn.plugin import parse_head
    from graspme_bench.baselines.maskrcnn.predict import predict
    from graspme_bench.baselines.maskrcnn.train import train
    from graspme_bench.leaderboard import make_entry
    from graspme_bench.score.api import score_records

    t_start = time.monotonic()
    budget = 60 * a.minutes
    amp = a.device.startswith("cuda")
    if amp and not torch.cuda.is_available():
        raise SystemExit("error: --device cuda but torch sees no CUDA GPU (use --device cpu for a dry run)")
    timings: dict = {"device": torch.cuda.get_device_name(0) if amp else "cpu", "cores": os.cpu_count(),
                     "budget_s": budget}
    data = a.data / a.split if a.image_size is None else a.data / f"{a.split}-{a.image_size}px"

    def left() -> float:
        return budget - (time.monotonic() - t_start)

    # 1. the scenes
    t0 = time.monotonic()
    subsets = [("train", a.train_scenes)] + ([("test", a.test_scenes)] if a.test_scenes else [])
    info = generate(Request(split=a.split, seed=0, subsets=("train", "test"), subset_scenes=tuple(subsets),
                            workers=a.workers, out=data, image_size=a.image_size), progress=True)
    made = sum(info["subsets"][s] for s in ("train", "test"))
    timings["generate_s"] = round(time.monotonic() - t0, 1)
    timings["scenes"] = made
    timings["scenes_per_s"] = round(made / max(timings["generate_s"], 1e-9), 1)

    name = a.config or {"simple": "R50-S-M-40", "complex": "R50-C-M-40", "part": "R50-P-M-40"}[a.split]
    over = {"image_size": a.image_size or info["image_size"], "batch_size": a.batch_size, "lr": a.lr,
            "warmup_iterations": a.warmup, "box_batch_size_per_image": a.roi_samples,
            "keypoint_head": parse_head(a.keypoint_head)}
    workers = max(0, min(a.workers, 16) - 2)
    run = a.out / "run"

    # 2. speed probes: a few iterations, then inference on a few test images
    probe_its = 3 if a.device == "cpu" else 30
    t0 = time.monotonic()
    probe = train(get_config(name).with_overrides(iterations=probe_its, **over), data, a.out / "probe",
                  device=a.device, amp=amp, loader_workers=workers, log=print)
    per_it = (time.monotonic() - t0) / probe_its  # includes the model's start: errs on the slow side
    probe_dir = data / "test"
    t0 = time.monotonic()
    n_probe = min(16, info["subsets"]["test"])
    predict(probe, probe_dir, a.device, batch_size=8, max_detections=a.max_detections, loader_workers=workers,
            limit=n_probe)
    per_image = (time.monotonic() - t0) / n_probe
    n_test = info["subsets"]["test"]
    reserve = 1.3 * per_image * n_test + 20 + 0.03 * n_test  # inference, then scoring
    iterations = max(1, int((left() - reserve) / per_it))
    timings.update(probe_s_per_iteration=round(per_it, 3), probe_s_per_image=round(per_image, 4),
                   iterations=iterations)
    print(f"training {iterations} iterations ({per_it:.3f} s each), then {n_test} test images", flush=True)

    # 3. train
    cfg = get_config(name).with_overrides(iterations=iterations, checkpoint_every=max(100, iterations // 4),
                                          **over)
    t0 = time.monotonic()
    final = train(cfg, data, run, device=a.device, amp=amp, loader_workers=workers, log=print)
    timings["train_s"] = round(time.monotonic() - t0, 1)
    timings["iterations_per_s"] = round(iterations / timings["train_s"], 2)

    # 4. inference and score
    t0 = time.monotonic()
    preds = predict(final, data / "test", a.device, batch_size=8, max_detections=a.max_detections,
                    loader_workers=workers, progress=True)
    timings["inference_s"] = round(time.monotonic() - t0, 1)
    timings["images_per_s"] = round(n_test / timings["inference_s"], 1)
    t0 = time.monotonic()
    report = score_records(preds, data=data / "test", class_agnostic=True)
    timings["score_s"] = round(time.monotonic() - t0, 1)
    timings["total_s"] = round(time.monotonic() - t_start, 1)

    # 5. the entry
    where = timings["device"]
    config = (f"benchmarks/gpu_reference.py --split {a.split} --minutes {a.minutes:g}: {name} from scratch, "
              f"{iterations} iterations of {a.batch_size} images at {over['image_size']} px, lr {a.lr:g}, "
              f"warm-up {a.warmup}, {a.roi_samples} ROI samples, bfloat16={amp}, on the first "
              f"{a.train_scenes} train scenes; {timings['total_s']:.0f} s in all on {where}; "
              f"baseline run maskrcnn --max-detections {a.max_detections}; score --class-agnostic")
    method = f"Mask R-CNN {name} (from scratch, {a.minutes:g} min on one GPU)"
    entry = make_entry(report, method, config=config, timings=timings)
    a.out.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(a.out / "predictions.json", dumps(preds))  # for `leaderboard add --floor`, rescoring
    write_json_atomic(a.out / "entry.json", entry, sort_keys=True)
    write_json_atomic(a.out / "timings.json", timings, sort_keys=True)
    m = report["metrics"]
    print(json.dumps({"timings": timings, "metrics": {k: m[k] for k in ("AP_manifold", "AP_bb", "AP_segm",
                                                                          "AP_kp", "IoU_clip", "mDist")}}))


if __name__ == "__main__":
    main()
