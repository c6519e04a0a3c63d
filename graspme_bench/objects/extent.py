"""Size range of an object type: the longest side of its instances, over sampled instances."""

from __future__ import annotations

import numpy as np

from graspme_bench.objects.instance import build_instance, sample_params
from graspme_bench.specs import ObjectDef


def size_range(defn: ObjectDef, samples: int = 24) -> tuple[float, float]:
    """(shortest, longest) longest side in metres: the range's corners plus random draws."""
    lows = {p.name: p.low for p in defn.params}
    highs = {p.name: p.high for p in defn.params}
    sides = [float(np.ptp(build_instance(defn, q).vertices, axis=0).max()) for q in (lows, highs)]
    rng = np.random.default_rng(0)
    for _ in range(samples):
        sides.append(float(np.ptp(build_instance(defn, sample_params(defn, rng)).vertices, axis=0).max()))
    return min(sides), max(sides)
