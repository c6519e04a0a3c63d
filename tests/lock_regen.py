"""Regenerate locked scenes and name how they differ from the lock (scene, file, first field,
environment). Imported by the lock tests; run as a script by the CPU-independence test, in a
fresh interpreter whose environment picks other CPU kernels:

    python -m tests.lock_regen SPLIT SUBSET:I,J,... [SUBSET:...]   # prints a JSON list
    python -m tests.lock_regen --raw SPLIT SUBSET:I,J,...          # digests at full precision

With --raw nothing is rounded before it is stored (floats at full float64 precision), so any
last-bit difference on the byte path shows, even one the stored precision would absorb.
"""

from __future__ import annotations

import json
import sys

from graspme_bench.dataset.layout import FILES, first_difference
from graspme_bench.generate import run_shard
from graspme_bench.generate.lock import lock_entry
from graspme_bench.generate.worker import environment
from graspme_bench.specs.registry import read_lock


def lock_mismatches(split: str, records: list[dict]) -> list[str]:
    """For each made scene that differs from the lock: scene, file and (for the annotations) the
    first differing field with both values; and, when any differs, how this environment differs
    from the lock's (libraries, CPU)."""
    lock = read_lock(split)
    out = []
    for rec in records:
        e = _entry(lock, rec["subset"], rec["index"])
        got = lock_entry(rec)
        for k in (*FILES, "annotations"):
            if got[k] != e[k]:
                where = f"{split}/{rec['subset']} scene {rec['index']:06d} {k}"
                if k == "annotations" and "coco" in e:
                    d = first_difference(json.loads(e["coco"]), json.loads(got["coco"]))
                    where += f": {d[0]} is {d[1]!r} in the lock, {d[2]!r} here"
                out.append(where)
    if out:
        env, here = lock.get("environment", {}), environment()
        other = [f"{k} {env[k]!r} in the lock, {here.get(k)!r} here" for k in env if env[k] != here.get(k)]
        out.append("environment: " + (", ".join(other) or "same libraries and CPU as the lock's"))
    return out


def _entry(lock: dict, subset: str, index: int) -> dict:
    return next(e for e in lock["subsets"][subset] if e["index"] == index)


def regenerate(split: str, picks: dict[str, list[int]]) -> list[dict]:
    """The scenes `picks` (subset -> indices) made here with the official settings, each record
    tagged with its subset."""
    lock = read_lock(split)
    out = []
    for subset, indices in picks.items():
        records, _ = run_shard(split, 0, subset, indices, None, lock["image_size"])
        out += [{**r, "subset": subset} for r in records]
    return out


def unrounded() -> None:
    """From here on, floats reach the annotations unrounded (for --raw)."""
    import graspme_bench.annotate
    import graspme_bench.generate.scene

    def keep(x, ndigits=None):
        return float(x)

    graspme_bench.annotate.round = keep  # shadows the builtin in that module only
    graspme_bench.generate.scene.round = keep


def raw_digests(split: str, picks: dict[str, list[int]]) -> dict[str, str]:
    return {f"{r['subset']}/{r['index']}": lock_entry(r)["annotations"] for r in regenerate(split, picks)}


if __name__ == "__main__":
    args = sys.argv[1:]
    raw = args[0] == "--raw"
    split, picks = args[raw], {}
    for arg in args[raw + 1:]:
        subset, indices = arg.split(":")
        picks[subset] = [int(i) for i in indices.split(",")]
    if raw:
        unrounded()
        print(json.dumps(raw_digests(split, picks)))
    else:
        print(json.dumps(lock_mismatches(split, regenerate(split, picks))))
