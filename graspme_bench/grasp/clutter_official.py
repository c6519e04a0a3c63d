"""Clutter figures on the leaderboard: an entry's `clutter` field, made from a `clutter` report of
the official protocol (clutter.OFFICIAL: the first 50 test scenes, seed 0, top-down) on the
entry's official ground truth, and the checks `leaderboard check` runs on it
(docs/GRASPING.md, "Clearing the table")."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

from graspme_bench.errors import GraspmeError
from graspme_bench.grasp.clutter import CLUTTER_VERSION, OFFICIAL, settings
from graspme_bench.io import same_json

FIGURES = ("gsr", "dr", "attempts_per_object")


def official_settings() -> dict:
    """As a report written to JSON and read back holds them (tuples become lists)."""
    return json.loads(json.dumps(settings(OFFICIAL["seed"], OFFICIAL["approach"])))


def read_clutter_report(path: Path) -> tuple[dict, str]:
    """A `clutter --json` report and the SHA-256 of its bytes."""
    try:
        raw = Path(path).read_bytes()
        report = json.loads(raw)
    except (OSError, ValueError) as e:
        why = getattr(e, "strerror", None) or e
        raise GraspmeError(f"cannot read clutter report {path}: {why}") from None
    if not isinstance(report, dict) or "clutter_version" not in report or \
            not isinstance(report.get("overall"), dict) or not isinstance(report.get("ground_truth"), dict):
        raise GraspmeError(f"{path} is not a clutter report "
                           "(`graspme-bench clutter PLUGIN ... --json REPORT`)")
    return report, hashlib.sha256(raw).hexdigest()


def report_problem(report: dict) -> str | None:
    """Why a clutter report is not one of the official protocol (None: it is)."""
    if report.get("clutter_version") != CLUTTER_VERSION:
        return (f"the clutter report is of protocol {report.get('clutter_version')}, not {CLUTTER_VERSION}: "
                f"run `graspme-bench clutter` again")
    if not same_json(report.get("settings"), official_settings()):
        return ("the clutter report was not made with the official settings "
                "(--grasp-seed 0, --approach top)")
    if not same_json(report["ground_truth"].get("scenes"), list(range(OFFICIAL["scenes"]))):
        return (f"the clutter report does not cover the official first {OFFICIAL['scenes']} scenes "
                f"(--scenes {OFFICIAL['scenes']})")
    if any(k not in report["overall"] for k in FIGURES):
        return "the clutter report lacks its figures"
    return None


def _figure(overall: dict, key: str) -> dict | None:
    v = overall.get(key)
    if v is None:
        return None
    scale = 1 if key == "attempts_per_object" else 100  # rates in %, attempts as they are
    return {"value": round(scale * v, 2), "ci95": [round(scale * c, 2) for c in overall[f"{key}_ci95"]]}


def entry_clutter(report: dict, report_sha256: str) -> dict:
    """The entry's `clutter` field: the protocol, the plugin and its files' digests, the ground
    truth's digest and the figures (GSR and DR in %, attempts per object), each with its interval."""
    problem = report_problem(report)
    if problem:
        raise GraspmeError(problem)
    o = report["overall"]
    return {"clutter_version": report["clutter_version"], "settings": report["settings"],
            "scenes": len(report["ground_truth"]["scenes"]), "plugin": report.get("plugin"),
            "annotations_sha256": report["ground_truth"].get("annotations_sha256"),
            "report_sha256": report_sha256, "objects": o.get("objects"), "attempts": o.get("attempts"),
            "figures": {k: _figure(o, k) for k in FIGURES}}


def clutter_problems(entry: dict) -> list[str]:
    """What is wrong with an entry's `clutter` (an empty list: nothing, or no clutter field)."""
    c = entry.get("clutter")
    if c is None:
        return []
    if not isinstance(c, dict) or not isinstance(c.get("figures"), dict):
        return ["its clutter field is not a clutter summary"]
    if c.get("clutter_version") != CLUTTER_VERSION:
        return [f"its clutter figures are of protocol {c.get('clutter_version')}, not {CLUTTER_VERSION}: "
                f"run clutter again"]
    out = []
    if not same_json([c.get("settings"), c.get("scenes")], [official_settings(), OFFICIAL["scenes"]]):
        out.append("its clutter figures were not made with the official protocol")
    if c.get("annotations_sha256") != entry.get("dataset_sha256"):
        out.append("its clutter report was made on other ground truth than the entry's")
    r = entry.get("reproduce")
    plugin = c.get("plugin") if isinstance(c.get("plugin"), dict) else {}
    if isinstance(r, dict) and (plugin.get("name") != r.get("baseline") or
                                any(not same_json(plugin.get("options", {}).get(k), v)
                                    for k, v in (r.get("options") or {}).items())):
        out.append("its clutter report was made with another plugin or options than the entry reproduces")
    if set(c["figures"]) != set(FIGURES):
        out.append("its clutter figures are incomplete")
    elif not all(figure_ok(f) for f in c["figures"].values()):
        out.append("its clutter figures are not numbers with a 95 % interval")
    return out


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def figure_ok(f) -> bool:
    """A figure as entry_clutter writes it: None, or a finite value with a two-number interval."""
    if f is None:
        return True
    ci = f.get("ci95") if isinstance(f, dict) else None
    return isinstance(ci, list) and len(ci) == 2 and all(map(_number, [f.get("value"), *ci]))


def official_clutter_of(plugin: str, options: dict, subset_dir: Path, workers: int = 1,
                        log=lambda m: None) -> tuple[dict, str]:
    """The official clutter report of a baseline, read back as `leaderboard add --clutter` reads
    one: the report and the SHA-256 of its bytes."""
    import tempfile

    from graspme_bench.grasp.clutter import clutter
    from graspme_bench.io import dumps

    report = clutter(plugin, subset_dir, scenes=OFFICIAL["scenes"], options=dict(options),
                     seed=OFFICIAL["seed"], approach=OFFICIAL["approach"], workers=workers, log=log)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "clutter.json"
        out.write_bytes(dumps(report))
        return read_clutter_report(out)
