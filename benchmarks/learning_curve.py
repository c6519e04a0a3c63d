"""A training run's learning curve (not a test): every kept snapshot of a Mask R-CNN run
(`baseline train maskrcnn --keep-every N`: RUN/model_N.pt, and RUN/model_final.pt) run on a
held-out subset and scored, class-agnostic.

    python benchmarks/learning_curve.py --run runs/R50-P-M-cpu --data data/curve-part/val \\
        [--png docs/learning_curve_part.png] [--max-detections 10] [--proposals 200]

A run continued from another's final weights (`baseline train maskrcnn --init
RUN/model_final.pt`) counts its iterations from zero: `--run DIR:OFFSET` adds OFFSET to them
(`--run runs/R50-P-M-cpu --run runs/R50-P-M-cpu-4000:2400`: one curve of both).

`--rows FILE` (repeatable) takes rows a previous run printed (its saved output: the JSON list of
its last line) instead of scoring those snapshots again, e.g. to draw the PNG of a run continued
since (`--rows curve-4000.json --run runs/R50-P-M-cpu-6000:4000`) or with no `--run` at all.

One JSON line per snapshot as it is scored (iterations, AP_manifold, AP_bb, AP_segm, AP_kp,
AP_kp_sym, IoU_clip, mDist, mDist_paper, matched); the last line is the JSON list. --png draws
the APs and IoU_clip (0-100) and mDist (px) against the iterations.
"""

from __future__ import annotations

import argparse
import io
import json
import re
from pathlib import Path

KEYS = ("AP_manifold", "AP_bb", "AP_segm", "AP_kp", "AP_kp_sym", "IoU_clip", "mDist", "mDist_paper",
        "matched")
COLORS = {"AP_manifold": (214, 39, 40), "AP_bb": (127, 127, 127), "AP_segm": (148, 103, 189),
          "AP_kp": (31, 119, 180), "IoU_clip": (44, 160, 44), "mDist": (255, 127, 14)}


def snapshots(run: Path) -> list[tuple[int, Path]]:
    """(iterations, file) of every kept snapshot, in order; model_final.pt counts its own."""
    import torch

    out = [(int(m.group(1)), p) for p in run.glob("model_*.pt")
           if (m := re.fullmatch(r"model_(\d+)\.pt", p.name))]
    final = run / "model_final.pt"
    if final.exists():
        out.append((int(torch.load(final, map_location="cpu", weights_only=True)["iterations"]), final))
    return sorted(out)


def chart(rows: list[dict], title: str) -> bytes:
    """Two panels: the APs and IoU_clip (0-100), and mDist (px), against the iterations."""
    from PIL import Image, ImageDraw

    w, h, left, top, panel = 760, 300, 50, 30, 320
    img = Image.new("RGB", (w, h), (255, 255, 255))
    d = ImageDraw.Draw(img)
    d.text((left, 8), title, fill=(0, 0, 0))
    xmax = max(r["iterations"] for r in rows) or 1
    plot_h = h - top - 40
    dmax = max([r["mDist"] or 0 for r in rows] + [1.0])
    panels = ((("AP_manifold", "AP_bb", "AP_segm", "AP_kp", "IoU_clip"), 100.0, ""),
              (("mDist",), dmax * 1.1, " px"))
    for p, (keys, ymax, unit) in enumerate(panels):
        x0 = left + p * (panel + 50)
        for k in range(5):
            yy = top + plot_h - k * plot_h / 4
            d.line((x0, yy, x0 + panel, yy), fill=(225, 225, 225))
            d.text((x0 - 40, yy - 6), f"{ymax * k / 4:.0f}{unit}", fill=(0, 0, 0))
        d.text((x0 + panel // 2 - 30, top + plot_h + 8), "iterations", fill=(0, 0, 0))
        d.text((x0 + panel - 30, top + plot_h + 8), str(xmax), fill=(0, 0, 0))
        for j, key in enumerate(keys):
            pts = [(x0 + panel * r["iterations"] / xmax, top + plot_h - plot_h * (r[key] or 0) / ymax)
                   for r in rows]
            d.line(pts, fill=COLORS[key], width=2)
            for x, y in pts:
                d.ellipse((x - 3, y - 3, x + 3, y + 3), fill=COLORS[key])
            d.text((x0 + 8 + 75 * j, top + 4), key, fill=COLORS[key])
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", action="append", default=[], help="DIR or DIR:OFFSET; repeatable")
    ap.add_argument("--rows", action="append", type=Path, default=[],
                    help="a previous run's saved output (its last line: the JSON list); repeatable")
    ap.add_argument("--data", type=Path, required=True, help="a subset folder (held out: val)")
    ap.add_argument("--png", type=Path)
    ap.add_argument("--title", help="the PNG's title (default: the runs' names, the data, the count)")
    ap.add_argument("--max-detections", type=int, default=10)
    ap.add_argument("--proposals", type=int, default=200)
    args = ap.parse_args()
    from graspme_bench.baselines.maskrcnn.predict import predict
    from graspme_bench.score.api import score_records

    if not args.run and not args.rows:
        ap.error("give --run DIR or --rows FILE")
    runs = []
    for text in args.run:
        folder, _, offset = text.partition(":")
        runs += [(it + int(offset or 0), path) for it, path in snapshots(Path(folder))]
    rows = [row for f in args.rows for row in json.loads(f.read_text().strip().splitlines()[-1])]
    for it, path in sorted(runs):
        preds = predict(path, args.data, max_detections=args.max_detections, proposals=args.proposals,
                        batch_size=1)
        m = score_records(preds, data=args.data, class_agnostic=True)["metrics"]
        rows.append({"iterations": it, "snapshot": path.name, **{k: m[k] for k in KEYS}})
        print(json.dumps(rows[-1]), flush=True)
    rows.sort(key=lambda r: r["iterations"])
    if args.png and rows:
        names = " + ".join([Path(t.partition(":")[0]).name for t in args.run] + [f.stem for f in args.rows])
        title = args.title or f"{names} on {args.data} ({len(rows)} snapshots, class-agnostic)"
        args.png.write_bytes(chart(rows, title))
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
