"""Scoring speed (not a test; prints ratios measured in one run).

    python benchmarks/bench_score.py [--images 4000] [--dets 100]

A synthetic workload shaped like a test subset: `--images` images of 512 x 512 with about 5
objects each (K = 10, masks, boxes, keypoints) and `--dets` detections per image (5 near the
ground truth, the rest anywhere), with masks and keypoints. It times our whole `score`
(reading and validating the file included, every metric of the report) and, in the same run,
pycocotools' COCOeval for bbox, segm and keypoints alone (from the parsed files), each in a
fresh process so that each peak memory is its own. The last line is one JSON object:
`score_s`, `pycocotools_s`, `ratio` (target <= 0.6 since metric 1.2) and `peak_rss_mb` (of score;
target <= 2500).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from graspme_bench.score.api import score_file

K = 10
SIZE = 512
TYPES = [("banana", "line", 5), ("bottle", "line", 4), ("camera", "surface", 4), ("can", "line", 2),
         ("grenade", "line", 3), ("gun", "surface", 4), ("mug", "line", 3), ("pliers", "line", 4)]


def _box_rle(box):
    x, y, w, h = box
    return mask_utils.frPyObjects([[x, y, x + w, y, x + w, y + h, x, y + h]], SIZE, SIZE)[0]


def synthetic(images: int, dets: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    cats = [{"id": i + 1, "name": n, "supercategory": "object", "keypoints": [f"kp{j}" for j in range(K)],
             "skeleton": [], "manifold": m, "symmetry": "none", "num_object_keypoints": k}
            for i, (n, m, k) in enumerate(TYPES)]
    gt_images, anns, preds = [], [], []
    for im in range(images):
        gt_images.append({"id": im, "file_name": f"{im:06d}.png", "width": SIZE, "height": SIZE})
        boxes = []
        for o in range(int(rng.integers(3, 8))):
            cid = int(rng.integers(1, len(TYPES) + 1))
            k = TYPES[cid - 1][2]
            w, h = rng.uniform(30, 160, 2)
            x, y = rng.uniform(0, SIZE - w), rng.uniform(0, SIZE - h)
            rle = _box_rle([x, y, w, h])
            kp = np.zeros((K, 3))
            kp[:, :2] = rng.uniform([x, y], [x + w, y + h], (K, 2))
            kp[:k, 2] = rng.choice([1, 2], k)
            anns.append({"id": im * 100 + o + 1, "image_id": im, "category_id": cid, "iscrowd": 0,
                         "area": float(mask_utils.area(rle)),
                         "bbox": [float(v) for v in mask_utils.toBbox(rle)],
                         "segmentation": {"size": [SIZE, SIZE], "counts": rle["counts"].decode()},
                         "keypoints": [round(float(v), 3) for v in kp.reshape(-1)], "num_keypoints": k})
            boxes.append((cid, [x, y, w, h], kp))
        for d in range(dets):
            if d < len(boxes):
                cid, (x, y, w, h), kp = boxes[d]
                x, y = x + rng.normal(0, 3), y + rng.normal(0, 3)
                kp = kp.copy()
                kp[:, :2] += rng.normal(0, 4, (K, 2))
            else:
                cid = int(rng.integers(1, len(TYPES) + 1))
                w, h = rng.uniform(20, 160, 2)
                x, y = rng.uniform(0, SIZE - w), rng.uniform(0, SIZE - h)
                kp = np.ones((K, 3))
                kp[:, :2] = rng.uniform([x, y], [x + w, y + h], (K, 2))
            rle = _box_rle([x, y, w, h])
            preds.append({"image_id": im, "category_id": cid, "score": round(float(rng.random()), 4),
                          "bbox": [round(float(v), 2) for v in (x, y, w, h)],
                          "segmentation": {"size": [SIZE, SIZE], "counts": rle["counts"].decode()},
                          "keypoints": [round(float(v), 2) for v in kp.reshape(-1)]})
    return {"images": gt_images, "annotations": anns, "categories": cats,
            "info": {"split": "synthetic", "subset": "test"}}, preds


def pycocotools_alone(gt: dict, preds: list[dict]) -> float:
    """COCOeval bbox + segm + keypoints as a user would run it, from the parsed files."""
    t = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):
        c = COCO()
        c.dataset = gt
        c.createIndex()
        for iou_type, field in (("bbox", "bbox"), ("segm", "segmentation"), ("keypoints", "keypoints")):
            dts = [{"image_id": p["image_id"], "category_id": p["category_id"], "score": p["score"],
                    field: p[field]} for p in preds]
            E = COCOeval(c, c.loadRes(dts), iou_type)
            if iou_type == "keypoints":
                E.params.kpt_oks_sigmas = np.full(K, 0.05)
            E.evaluate()
            E.accumulate()
            E.summarize()
    return time.perf_counter() - t


def _child(kind: str, tmp: Path) -> None:
    """Run one side in this (fresh) process; print its time and peak memory as JSON."""
    sub = tmp / "test"
    t = time.perf_counter()
    if kind == "score":
        report = score_file(tmp / "preds.json", data=sub, log=lambda m: None)
        extra = report["metrics"]
    else:
        gt = json.loads((sub / "annotations.json").read_text())
        preds = json.loads((tmp / "preds.json").read_text())
        t = time.perf_counter()  # pycocotools alone: its three evaluations, not our file reading
        pycocotools_alone(gt, preds)
        extra = {}
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"seconds": time.perf_counter() - t, "peak_rss_mb": peak, "metrics": extra}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--images", type=int, default=4000)
    ap.add_argument("--dets", type=int, default=100)
    ap.add_argument("--child", choices=["score", "pycocotools"], help=argparse.SUPPRESS)
    ap.add_argument("--dir", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return _child(args.child, args.dir)
    gt, preds = synthetic(args.images, args.dets)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sub = tmp / "test"
        sub.mkdir()
        (sub / "annotations.json").write_text(json.dumps(gt))
        (tmp / "dataset.json").write_text(json.dumps({"num_keypoints": K, "oks_sigma": 0.05}))
        (tmp / "preds.json").write_text(json.dumps(preds))
        size = (tmp / "preds.json").stat().st_size / 2**20
        print(f"{args.images} images, {len(gt['annotations'])} objects, {len(preds)} predictions "
              f"({size:.0f} MB)")
        del gt, preds
        out = {}
        for kind in ("score", "pycocotools"):
            r = subprocess.run([sys.executable, __file__, "--child", kind, "--dir", str(tmp)],
                               capture_output=True, text=True, check=True)
            out[kind] = json.loads(r.stdout.strip().splitlines()[-1])
            print(f"{kind}: {out[kind]['seconds']:.1f} s, peak RSS {out[kind]['peak_rss_mb']:.0f} MB "
                  f"{json.dumps(out[kind]['metrics']) if out[kind]['metrics'] else ''}")
    s, p = out["score"], out["pycocotools"]
    print(json.dumps({"score_s": round(s["seconds"], 2), "pycocotools_s": round(p["seconds"], 2),
                      "ratio": round(s["seconds"] / p["seconds"], 3),
                      "peak_rss_mb": round(s["peak_rss_mb"], 1),
                      "pycocotools_peak_rss_mb": round(p["peak_rss_mb"], 1),
                      "images": args.images, "predictions": args.images * args.dets}))


if __name__ == "__main__":
    main()
