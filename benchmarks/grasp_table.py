"""Print the grasp track's table (docs/BENCHMARKS.md) from the leaderboard's entries: per split
and method, held % over all objects and over the matched ones, with the ceiling and floor on the
same objects, and AP_manifold beside them for the methods scored on the images.

    python benchmarks/grasp_table.py [--root leaderboard]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from graspme_bench import leaderboard as lb
from graspme_bench.planner_board import load_planner_entries
from graspme_bench.specs.registry import SPLITS


def _f(fig: dict | None) -> str:
    return "–" if not fig else f"{fig['held']:.1f} ({fig['ci95'][0]:.1f}-{fig['ci95'][1]:.1f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=None)
    args = ap.parse_args()
    root = args.root or lb.board_dir()
    rows = [(e, lb.ranked(e["report"])) for _, e in lb.load_entries(root) if e.get("grasps")]
    rows += [(e, None) for _, e in load_planner_entries(root) if e]
    print("| split | method | AP_manifold | objects | held % all objects | held % matched | matched | "
          "collided % | ceiling % | floor % |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for split in SPLITS:
        mine = sorted((r for r in rows if r[0]["split"] == split),
                      key=lambda r: -(r[0]["grasps"]["figures"]["held_all"] or {}).get("held", -1))
        for e, ap_m in mine:
            g, f = e["grasps"], e["grasps"]["figures"]
            ap_cell = "–" if ap_m is None else f"{ap_m:.1f}"
            collided = (f["held_all"] or {}).get("collided")
            print(f"| {split} | {e['method']} | {ap_cell} | {g['objects']} | {_f(f['held_all'])} | "
                  f"{_f(f['held_matched'])} | {g['matched']} | {collided if collided is not None else '–'} | "
                  f"{_f(f['ceiling_all'])} | {_f(f['floor_all'])} |")


if __name__ == "__main__":
    main()
