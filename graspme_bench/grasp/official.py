"""The leaderboard's grasp track: an entry's `grasps` field, made from a grasp-eval report of the
official protocol (evaluate.OFFICIAL) on the entry's own predictions and official ground truth,
and the checks `leaderboard check` runs on it (docs/GRASPING.md, "On the leaderboard")."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from graspme_bench.errors import GraspmeError
from graspme_bench.grasp.evaluate import OFFICIAL, REPORT_VERSION, settings
from graspme_bench.io import same_json

# figure name -> (method, which objects): held % over all objects tried (an unmatched object's
# grasps failed) and over the matched ones, for the predictions and the ceiling and floor
FIGURES = {"held_all": ("predictions", "overall"), "held_matched": ("predictions", "matched"),
           "ceiling_all": ("ground_truth", "overall"), "ceiling_matched": ("ground_truth", "matched"),
           "floor_all": ("random", "overall"), "floor_matched": ("random", "matched")}


def official_settings() -> dict:
    """As a report written to JSON and read back holds them (tuples become lists)."""
    made = settings(OFFICIAL["seed"], OFFICIAL["grasps_per_object"], OFFICIAL["approach"],
                    OFFICIAL["class_agnostic"])
    return json.loads(json.dumps(made))


def _figure(summary: dict | None) -> dict | None:
    if not summary or not summary.get("trials"):
        return None
    lo, hi = summary["ci95"]
    return {"held": round(100 * summary["success"], 2), "ci95": [round(100 * lo, 2), round(100 * hi, 2)],
            "objects": summary["objects"], "collided": round(100 * summary["collided"], 2)}


def read_grasp_report(path: Path) -> tuple[dict, str]:
    """A grasp-eval --json report and the SHA-256 of its bytes."""
    try:
        raw = Path(path).read_bytes()
        report = json.loads(raw)
    except (OSError, ValueError) as e:
        raise GraspmeError(f"cannot read grasp report {path}: {getattr(e, 'strerror', None) or e}") from None
    if not isinstance(report, dict) or not isinstance(report.get("methods"), dict) or \
            not isinstance(report.get("ground_truth"), dict):
        raise GraspmeError(f"{path} is not a grasp-eval report (`graspme-bench grasp-eval ... --official "
                           f"--json REPORT`)")
    return report, hashlib.sha256(raw).hexdigest()


def report_problem(report: dict) -> str | None:
    """Why a grasp report is not one of the official protocol (None: it is)."""
    version = report.get("grasp_eval_version")
    if version != REPORT_VERSION:
        return (f"the grasp report is of protocol {version}, not {REPORT_VERSION}: run "
                f"`graspme-bench grasp-eval PREDS --official` again")
    if not same_json(report.get("settings"), official_settings()):
        return "the grasp report was not made with the official protocol: run `grasp-eval PREDS --official`"
    if not same_json(report["ground_truth"].get("images"), OFFICIAL["scenes"]):
        return (f"the grasp report covers {report['ground_truth'].get('images')} scenes, not the official "
                f"first {OFFICIAL['scenes']}")
    if any(not isinstance(report["methods"].get(m), dict) for m, _ in FIGURES.values()):
        return "the grasp report lacks a method's figures"
    return None


def entry_grasps(report: dict, report_sha256: str) -> dict:
    """The entry's `grasps` field: the protocol, the digests that tie it to the entry's predictions
    and ground truth, and the figures (held %, its 95 % interval over objects, collided %)."""
    problem = report_problem(report)
    if problem:
        raise GraspmeError(problem)
    gt = report["ground_truth"]
    return {"grasp_eval_version": report["grasp_eval_version"], "settings": report["settings"],
            "scenes": gt["images"], "predictions_sha256": (report.get("predictions") or {}).get("sha256"),
            "annotations_sha256": gt.get("annotations_sha256"), "report_sha256": report_sha256,
            "objects": gt.get("tried"), "matched": gt.get("matched"),
            "figures": {k: _figure(report["methods"][m].get(which)) for k, (m, which) in FIGURES.items()}}


def grasps_problems(entry: dict) -> list[str]:
    """What is wrong with an entry's `grasps` (an empty list: nothing, or no grasps field)."""
    g = entry.get("grasps")
    if g is None:
        return []
    if not isinstance(g, dict) or not isinstance(g.get("figures"), dict):
        return ["its grasps field is not a grasp-eval summary"]
    if g.get("grasp_eval_version") != REPORT_VERSION:
        return [f"its grasp figures are of protocol {g.get('grasp_eval_version')}, not {REPORT_VERSION}: "
                f"run grasp-eval --official again"]
    out = []
    if not same_json([g.get("settings"), g.get("scenes")], [official_settings(), OFFICIAL["scenes"]]):
        out.append("its grasp figures were not made with the official protocol")
    if g.get("predictions_sha256") != entry.get("predictions_sha256"):
        out.append("its grasp report was made from other predictions than the ones scored")
    if g.get("annotations_sha256") != entry.get("dataset_sha256"):
        out.append("its grasp report was made on other ground truth than the entry's")
    if set(g["figures"]) != set(FIGURES):
        out.append("its grasp figures are incomplete")
    return out


def official_grasp_eval(preds_path: Path, subset_dir: Path, workers: int = 1, progress: bool = False,
                        log=lambda m: None) -> dict:
    """grasp-eval with the official protocol's settings (what `grasp-eval --official` runs)."""
    from graspme_bench.grasp.evaluate import grasp_eval

    return grasp_eval(preds_path, subset_dir, grasps_per_object=OFFICIAL["grasps_per_object"],
                      seed=OFFICIAL["seed"], approach=OFFICIAL["approach"], scenes=OFFICIAL["scenes"],
                      class_agnostic=OFFICIAL["class_agnostic"], workers=workers, progress=progress, log=log)


def official_report_of(data: bytes, subset_dir: Path, workers: int = 1, log=lambda m: None,
                       name: str = "predictions.json") -> tuple[dict, str]:
    """The official grasp report of a predictions or grasp file given as bytes (written as `name`
    in a temporary folder, as a user's file would be), read back as `leaderboard add --grasps`
    reads one: the report and the SHA-256 of its bytes."""
    import tempfile

    from graspme_bench.grasp.evaluate import write_report

    with tempfile.TemporaryDirectory() as tmp:
        p, out = Path(tmp) / name, Path(tmp) / "grasps.json"
        p.write_bytes(data)
        write_report(official_grasp_eval(p, subset_dir, workers, log=log), out)
        return read_grasp_report(out)
