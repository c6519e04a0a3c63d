"""Are generated scenes at rest, and do they look right? Rebuild scenes from a subset's index at
their recorded poses and report, per object, whether it rests on something (its gap to the table
or another object: more than 1 mm is floating) and how deep it overlaps another (more than 2 mm
is interpenetrating); then step the physics 1 s more and report how far each object moves (issue
17 asks that none moves more than 1 mm or 1 degree). A measurement, not a test: one JSON line.

    python benchmarks/bench_at_rest.py data/part/test --scenes 50
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from graspme_bench.grasp.trial import TABLE_THICKNESS, scene_objects
from graspme_bench.sim.bullet import pb
from graspme_bench.sim.physics import TIME_STEP, Simulator


def _contact(sim: Simulator, body: int, others: list[int]) -> dict:
    """Gap (mm) to the nearest of `others` (0 when touching) and deepest overlap (mm) with any."""
    gap, depth = float("inf"), 0.0
    for other in others:
        pts = pb.getClosestPoints(body, other, distance=0.05, physicsClientId=sim.client)
        for p in pts:
            gap, depth = min(gap, max(p[8], 0.0)), max(depth, -p[8])
    return {"gap_mm": 1000 * min(gap, 0.05), "overlap_mm": 1000 * depth}  # 50 mm: nothing near


def moved(subset_dir: str, scenes: int, seconds: float = 1.0) -> list[dict]:
    tables, objects = scene_objects(subset_dir, set(range(scenes)))
    sim = Simulator(renderer="none")
    out = []
    try:
        for i in sorted(objects):
            sim.reset()
            table = sim.add_table(tables[i], tables[i], TABLE_THICKNESS, (0.5, 0.5, 0.5, 1.0))
            bodies = [(o, sim.add_object(o.instance, o.pose, (0.5, 0.5, 0.5, 1.0))) for o in objects[i]]
            look = {b: _contact(sim, b, [table, *(c for _, c in bodies if c != b)]) for _, b in bodies}
            sim.step(round(seconds / TIME_STEP))
            for o, b in bodies:
                p = sim.pose(b)
                q0, q1 = np.asarray(o.pose.orientation), np.asarray(p.orientation)
                out.append({"scene": i, "instance_id": o.instance_id, **look[b],
                            "mm": 1000 * float(np.linalg.norm(np.subtract(p.position, o.pose.position))),
                            "deg": float(np.degrees(2 * np.arccos(min(1.0, abs(float(q0 @ q1))))))})
    finally:
        sim.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("subset_dir")
    ap.add_argument("--scenes", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=1.0)
    a = ap.parse_args()
    m = moved(a.subset_dir, a.scenes, a.seconds)
    mm, deg = np.array([x["mm"] for x in m]), np.array([x["deg"] for x in m])
    gap, overlap = np.array([x["gap_mm"] for x in m]), np.array([x["overlap_mm"] for x in m])
    print(json.dumps({"subset": a.subset_dir, "scenes": a.scenes, "objects": len(m),
                      "moved_over_1mm": int((mm > 1).sum()), "turned_over_1deg": int((deg > 1).sum()),
                      "max_mm": round(float(mm.max()), 3), "max_deg": round(float(deg.max()), 3),
                      "median_mm": round(float(np.median(mm)), 4),
                      "floating_over_1mm": int((gap > 1).sum()), "max_gap_mm": round(float(gap.max()), 3),
                      "overlapping_over_2mm": int((overlap > 2).sum()),
                      "max_overlap_mm": round(float(overlap.max()), 3)}))


if __name__ == "__main__":
    main()
