"""TinyRenderer (canonical) against pybullet's EGL plugin on the same scenes (not a test).

    python benchmarks/bench_renderers.py [--scenes 20] [--size 512]

Per scene both renders, then per object: the IoU of its visible masks, and the agreement of
its keypoints' visibility flags. Also the time of a render. Last line: one JSON object with
`egl_speedup`, `mask_iou_mean`, `mask_iou_p05` and `visibility_agreement`.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from pycocotools import mask as mask_utils

from graspme_bench.generate.scene import make_scene
from graspme_bench.generate.worker import _simulator
from graspme_bench.specs.registry import get_split, split_objects


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", default="part")
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--size", type=int, default=512)
    args = ap.parse_args()
    spec = get_split(args.split)
    objs = split_objects(spec)
    recs, render_s = {}, {}
    for renderer in ("tiny", "egl"):
        sim = _simulator(renderer)
        make_scene(sim, spec, objs, 0, "val", 10**6, args.size, None)  # warm up
        recs[renderer], render_s[renderer] = [], 0.0
        for i in range(args.scenes):
            rec, t = make_scene(sim, spec, objs, 0, "val", i, args.size, None)
            recs[renderer].append(rec)
            render_s[renderer] += t.render
    ious, agree, total, missing = [], 0, 0, 0
    for a, b in zip(recs["tiny"], recs["egl"], strict=True):
        eb = {x["segmentation_id"]: x for x in b["annotations"]}
        for x in a["annotations"]:
            y = eb.get(x["segmentation_id"])
            if y is None:
                missing += 1
                ious.append(0.0)
                continue
            ious.append(float(mask_utils.iou([x["segmentation"]], [y["segmentation"]], [0])[0, 0]))
            va, vb = np.array(x["keypoints"][2::3]), np.array(y["keypoints"][2::3])
            real = va > 0
            agree += int((va[real] == vb[real]).sum())
            total += int(real.sum())
    ious = np.array(ious)
    speed = render_s["tiny"] / render_s["egl"]
    ms = {r: 1000 * render_s[r] / args.scenes for r in render_s}
    print(f"{args.scenes} scenes of {args.split} at {args.size} px: render {ms['tiny']:.1f} ms (tiny) vs "
          f"{ms['egl']:.1f} ms (egl): {speed:.2f}x")
    print(f"objects {len(ious)}: mask IoU mean {ious.mean():.4f}, 5th percentile "
          f"{np.percentile(ious, 5):.4f}, min {ious.min():.4f}; missing in egl {missing}; "
          f"keypoint flags agree {agree}/{total}")
    print(json.dumps({"egl_speedup": round(speed, 3), "mask_iou_mean": round(float(ious.mean()), 4),
                      "mask_iou_p05": round(float(np.percentile(ious, 5)), 4),
                      "visibility_agreement": round(agree / max(total, 1), 4), "objects": len(ious),
                      "scenes": args.scenes, "image_size": args.size}))


if __name__ == "__main__":
    main()
