"""Grasp planners on the leaderboard (leaderboard/planners/): methods that propose grasps, not
manifolds (rectangles or 6-DoF poses, docs/GRASPING.md), have no image metrics, so their entry
holds the grasp track's figures alone: `leaderboard add-planner GRASPS --method NAME` takes a
`grasp-eval GRASPS_FILE --official --json GRASPS` report. The checks are the grasp track's
(grasp/official.py): the official protocol, the official ground truth, the entry's digest; an
entry that says how to remake its grasps (`reproduce`, the depth-planner baseline) is re-run by
`leaderboard check --rescore`."""

from __future__ import annotations

import datetime
import hashlib
import json
from pathlib import Path

from graspme_bench.board_shared import (
    GRASP_COLUMNS,
    find_subset,
    grasp_cells,
    md_name,
    md_text,
    slug,
    text_problems,
)
from graspme_bench.errors import GraspmeError
from graspme_bench.io import same_json, write_json_atomic

PLANNER_KEYS = (
    "method",
    "url",
    "config",
    "split",
    "subset",
    "date",
    "predictions_sha256",
    "dataset_sha256",
    "grasps",
)
KINDS = ("rectangles", "poses")
# The built-in planner entry: (method, baseline, options, config shown on the board)
PLANNER_BASELINES = (
    (
        "Depth planner (depth image only)",
        "depth-planner",
        {"scenes": 100},
        "graspme-bench baseline run depth-planner --scenes 100",
    ),
)


def _digest(entry: dict) -> str:
    body = {k: entry[k] for k in PLANNER_KEYS}
    if "reproduce" in entry:
        body["reproduce"] = entry["reproduce"]
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def make_planner_entry(
    report: dict,
    report_sha256: str,
    method: str,
    url: str = "",
    config: str = "",
    reproduce: dict | None = None,
    date: str | None = None,
) -> dict:
    from graspme_bench.grasp.official import entry_grasps

    if not method.strip():
        raise GraspmeError("the method name must not be empty")
    kind = (report.get("predictions") or {}).get("kind")
    if kind not in KINDS:
        raise GraspmeError(
            "the grasp report is not of a grasp planner's file (rectangles or poses): a "
            "method with manifold predictions is added with `leaderboard add REPORT --grasps`"
        )
    grasps = entry_grasps(report, report_sha256)
    gt = report["ground_truth"]
    entry = {
        "method": method,
        "url": url,
        "config": config,
        "split": gt.get("split"),
        "subset": gt.get("subset"),
        "date": date or datetime.date.today().isoformat(),
        "predictions_sha256": grasps["predictions_sha256"],
        "dataset_sha256": grasps["annotations_sha256"],
        "grasps": {**grasps, "kind": kind},
    }
    if reproduce is not None:
        entry["reproduce"] = reproduce
    entry["entry_sha256"] = _digest(entry)
    return entry


def check_planner_entry(entry: dict, official: dict) -> list[str]:
    from graspme_bench.grasp.official import grasps_problems
    from graspme_bench.specs.registry import SPLITS

    missing = [k for k in (*PLANNER_KEYS, "entry_sha256") if k not in entry]
    if missing:
        return [f"missing field {missing[0]!r}"]
    if entry["entry_sha256"] != _digest(entry):
        return ["its content does not match its entry_sha256 (edited by hand?)"]
    if entry["split"] not in SPLITS:
        return [f"unknown split {entry['split']!r}"]
    out = text_problems(entry)
    key = f"{entry['split']}/{entry['subset']}"
    if official.get(key) != entry["dataset_sha256"]:
        out.append(f"its grasps were not tried on the official {key} (seed 0, 512 px) ground truth")
    if (entry["grasps"] or {}).get("kind") not in KINDS:
        out.append("its grasps are not a planner's (rectangles or poses)")
    return out + grasps_problems(entry)


def planner_dir(root: Path) -> Path:
    return Path(root) / "planners"


def load_planner_entries(root: Path) -> list[tuple[Path, dict]]:
    out = []
    for p in sorted(planner_dir(root).glob("*.json")):
        try:
            out.append((p, json.loads(p.read_bytes())))
        except ValueError:
            out.append((p, {}))
    return out


def add_planner(grasps_path: Path, method: str, url: str, config: str, root: Path, official: dict) -> Path:
    from graspme_bench.grasp.official import read_grasp_report

    report, sha = read_grasp_report(grasps_path)
    gt = report["ground_truth"]
    path = planner_dir(root) / f"{gt.get('split')}-{gt.get('subset')}-{slug(method)}.json"
    if Path(grasps_path).resolve() == path.resolve():  # before anything else: never its own input
        raise GraspmeError(f"not added: the entry would be written over its own input {grasps_path}; "
                           f"keep the report elsewhere")
    try:
        entry = make_planner_entry(report, sha, method, url, config)
    except GraspmeError as e:
        raise GraspmeError(f"not added: {e}") from None
    problems = check_planner_entry(entry, official)
    if problems:
        raise GraspmeError(f"not added: {problems[0]}")
    write_json_atomic(path, entry, sort_keys=True)
    return path


def planner_grasps(
    baseline: str, options: dict, subset_dir: Path, workers: int, log
) -> tuple[bytes, dict, str]:
    """A planner baseline's grasp file on `subset_dir`, and the official grasp report of it (and
    that report's SHA-256)."""
    from graspme_bench.baselines import registry
    from graspme_bench.grasp.official import official_report_of
    from graspme_bench.io import dumps

    plugin = registry.get(baseline)
    data = dumps({"format": plugin.output, "grasps": registry.run(plugin, subset_dir, dict(options))})
    report, sha = official_report_of(data, subset_dir, workers, log, name="grasps-file.json")
    return data, report, sha


def rescore_planner(entry: dict, subset_dir: Path, workers: int = 1, log=lambda m: None) -> list[str]:
    r = entry["reproduce"]
    if (
        not isinstance(r, dict)
        or not isinstance(r.get("baseline"), str)
        or not isinstance(r.get("options", {}), dict)
    ):
        return ['reproduce must be {"baseline": NAME, "options": {...}}']
    data, report, sha = planner_grasps(r["baseline"], r.get("options", {}), subset_dir, workers, log)
    if hashlib.sha256(data).hexdigest() != entry["predictions_sha256"]:
        return [f"baseline {r['baseline']} makes other grasps than the ones tried"]
    mine = make_planner_entry(report, sha, entry["method"])["grasps"]
    for k in ("objects", "matched", "figures"):
        if not same_json(mine[k], entry["grasps"].get(k)):
            return [
                f"grasp protocol re-run, {k} differ ({mine[k]} here, {entry['grasps'].get(k)} in the entry)"
            ]
    return []


def remake_planner_entries(
    data: Path, root: Path, official: dict, workers: int = 1, log=lambda m: None
) -> list[Path]:
    from graspme_bench.specs.registry import SPLITS

    written = []
    for split in SPLITS:
        sdir = find_subset(Path(data), split, "test")
        if sdir is None:
            continue
        for method, baseline, options, config in PLANNER_BASELINES:
            _, report, sha = planner_grasps(baseline, options, sdir, workers, log)
            entry = make_planner_entry(
                report, sha, method, config=config, reproduce={"baseline": baseline, "options": options}
            )
            problems = check_planner_entry(entry, official)
            if problems:
                raise GraspmeError(f"{split}/test {method}: {problems[0]}")
            path = planner_dir(root) / f"{split}-test-{slug(method)}.json"
            write_json_atomic(path, entry, sort_keys=True)
            written.append(path)
            log(f"wrote {path}")
    return written


def planner_rows(entries: list[dict], split: str) -> list[str]:
    """The grasp planners' table of a split (Markdown lines; none when it has no entry)."""

    rows = [e for e in entries if e.get("split") == split]
    if not rows:
        return []
    rows.sort(
        key=lambda e: (-((e["grasps"]["figures"].get("held_all") or {}).get("held") or -1), e["method"])
    )
    out = [
        "",
        f"Grasp planners on {split} (grasps, not manifolds: the grasp track alone)",
        "",
        "| method | subset | grasps | " + " | ".join(c for _, c in GRASP_COLUMNS) + " | config | date |",
        "|" + " --- |" * (len(GRASP_COLUMNS) + 5),
    ]
    for e in rows:
        name = md_name(e["method"], e["url"])
        out.append(
            f"| {name} | {e['subset']} | {e['grasps']['kind']} | "
            + " | ".join(grasp_cells(e))
            + f" | {md_text(e['config']) or '-'} | {md_text(str(e['date']))} |"
        )
    return out
