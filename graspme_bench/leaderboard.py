"""The leaderboard (leaderboard/): one JSON entry per (method, split, subset), rendered to
leaderboard/README.md with a table and a bar chart per split, and re-validated by `check`.

`leaderboard/official.json` holds the SHA-256 of the official subsets' annotations.json (seed
0, 512 px), so an entry scored on anything else is refused. Each entry carries the digest of
its own content, so an edited entry is caught.

An entry whose predictions anyone can make again (the oracle and random baselines) records how in
`reproduce` ({"baseline": NAME, "options": {...}}); `check --rescore DATA` then makes those
predictions on the official data in DATA, checks they are the ones scored (their SHA-256) and
scores them again: a number that does not follow from the predictions is caught.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import logging
from pathlib import Path

from PIL import Image, ImageDraw

from graspme_bench.board_shared import (
    CLUTTER_COLUMNS,
    GRASP_COLUMNS,
    clutter_rows,
    find_subset,
    grasp_cells,
    md_name,
    md_text,
    slug,
    text_problems,
)
from graspme_bench.dataset.layout import annotations_sha256
from graspme_bench.errors import GraspmeError
from graspme_bench.io import same_json, write_bytes_atomic, write_json_atomic
from graspme_bench.kept_predictions import keep, kept_problems, read_kept
from graspme_bench.resources import data_dir
from graspme_bench.score.report import METRIC_KEYS, METRIC_VERSION, RANKED_MODE
from graspme_bench.specs.registry import SPLITS, get_split

_log = logging.getLogger(__name__)

ENTRY_KEYS = ("method", "url", "config", "split", "subset", "seed", "date", "metric_version",
              "dataset_sha256", "split_spec_sha256", "predictions_sha256", "report")


def board_dir(writing: bool = False) -> Path:
    """The leaderboard folder when no --root is given: ./leaderboard when the current folder has
    one (a checkout, or a clone of the board a submitter works in), else the source checkout's
    (an editable install). From a wheel the board it ships (graspme_bench/_data/leaderboard) is
    read only: a command that writes says so instead of writing inside site-packages."""
    here = Path.cwd() / "leaderboard"
    if (here / "entries").is_dir():
        return here
    shipped = data_dir("leaderboard")
    if writing and shipped.parent.name == "_data":
        raise GraspmeError(f"no leaderboard/ folder here ({Path.cwd()}) to write to, and the one this "
                           f"installed package ships is read only: run in a clone of the benchmark "
                           f"(its leaderboard/) or give --root DIR")
    return shipped


def official_digests(root: Path | None = None) -> dict:
    """The official subsets' annotations digests: root's official.json, else the one shipped
    with the package (the benchmark's, in a wheel too)."""
    for p in ((root or board_dir()) / "official.json", data_dir("leaderboard") / "official.json"):
        if p.exists():
            return json.loads(p.read_bytes())
    return {}


# The built-in entries: (method, baseline, options, config shown on the board)
BASELINE_ENTRIES = (
    ("Oracle (ground truth)", "oracle", {}, "graspme-bench baseline run oracle"),
    ("Random (ground-truth boxes)", "random", {"seed": 0}, "graspme-bench baseline run random --seed 0"),
    ("Axis (ground-truth masks)", "axis", {"masks": "ground_truth"},
     "graspme-bench baseline run axis --masks ground_truth"),
)


# Entries scored under an earlier metric version, valid, shown below the current version's rows and
# marked, never ranked with them. None since metric 1.4: every entry keeps its predictions and is
# scored again at a bump (`leaderboard rescore`); those that had not were retired (leaderboard/retired/).
RETAINED_METRIC_VERSIONS: tuple[str, ...] = ()

# Optional fields, covered by the digest where present: how to remake the predictions, the
# floor (random keypoints in the entry's own boxes, scored alike), the run's timings, the grasp
# track's figures (grasp/official.py: grasp-eval --official on the entry's predictions), the
# clutter figures (grasp/clutter_official.py: `clutter` on the entry's method).
OPTIONAL_KEYS = ("reproduce", "floor", "timings", "grasps", "clutter")


def _digest(entry: dict) -> str:
    body = {k: entry[k] for k in ENTRY_KEYS}
    body.update({k: entry[k] for k in OPTIONAL_KEYS if k in entry})
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def make_entry(report: dict, method: str, url: str = "", config: str = "",
               date: str | None = None, reproduce: dict | None = None, floor: dict | None = None,
               timings: dict | None = None, grasps: dict | None = None, clutter: dict | None = None) -> dict:
    """A leaderboard entry for a score report. `floor`: the report of random keypoints in this
    method's own boxes (`baseline run random --boxes PREDS`), scored alike; kept as its metrics.
    `grasps`: the grasp track's field (grasp/official.py entry_grasps); `clutter`: the clutter
    figures' (grasp/clutter_official.py entry_clutter)."""
    ds = report.get("dataset", {})
    if not method.strip():
        raise GraspmeError("the method name must not be empty")
    entry = {"method": method, "url": url, "config": config, "split": ds.get("split"),
             "subset": ds.get("subset"), "seed": ds.get("seed"),
             "date": date or datetime.date.today().isoformat(),
             "metric_version": report.get("metric_version"), "dataset_sha256": ds.get("annotations_sha256"),
             "split_spec_sha256": ds.get("split_spec_sha256"),
             "predictions_sha256": report.get("predictions", {}).get("sha256"), "report": report}
    if reproduce is not None:
        entry["reproduce"] = reproduce
    if floor is not None:
        entry["floor"] = floor_of(floor, report)
    if timings is not None:
        entry["timings"] = timings
    if grasps is not None:
        entry["grasps"] = grasps
    if clutter is not None:
        entry["clutter"] = clutter
    entry["entry_sha256"] = _digest(entry)
    return entry


def floor_of(floor_report: dict, report: dict) -> dict:
    """The entry's `floor` field from the random-in-its-boxes report: refused unless scored on the
    same ground truth and alike (class-agnostic or not)."""
    def truth(r: dict):
        return r.get("dataset", {}).get("annotations_sha256"), r.get("class_agnostic")

    same = truth(floor_report) == truth(report)
    if not same or "metrics" not in floor_report:
        raise GraspmeError("the floor report is not scored on the same ground truth and alike "
                           "(class-agnostic or not) as the entry's")
    out = {"method": "Random (in this entry's boxes)", "metrics": floor_report["metrics"],
           "predictions_sha256": floor_report.get("predictions", {}).get("sha256")}
    if "ranking" in floor_report:
        out["ranking"] = floor_report["ranking"]
    return out


def _read_report(path: Path) -> dict:
    try:
        report = json.loads(Path(path).read_bytes())
    except (OSError, ValueError):
        report = None
    if not isinstance(report, dict) or not isinstance(report.get("dataset"), dict):
        raise GraspmeError(f"{path} is not a score report: add the report that "
                           f"`graspme-bench score PREDS ... --json REPORT` writes, not a predictions file")
    return report


def _read_predictions(path: Path | None, report: dict) -> bytes:
    """The predictions file the report scored (the entry keeps it): its SHA-256 must be the
    report's."""
    if path is None:
        raise GraspmeError("not added: give --predictions PREDS, the file the report scored: every entry "
                           "keeps its predictions (leaderboard/predictions/), so that a later metric version "
                           "can score them again")
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise GraspmeError(f"not added: cannot read {path}: {e.strerror}") from None
    want = (report.get("predictions") or {}).get("sha256")
    if hashlib.sha256(data).hexdigest() != want:
        raise GraspmeError(f"not added: {path} is not the predictions file the report scored (its SHA-256 "
                           f"is not the report's predictions.sha256)")
    return data


def add(report_path: Path, method: str, url: str = "", config: str = "", root: Path | None = None,
        floor_path: Path | None = None, grasps_path: Path | None = None,
        clutter_path: Path | None = None, predictions_path: Path | None = None) -> Path:
    report = _read_report(report_path)
    predictions = _read_predictions(predictions_path, report)
    floor = _read_report(floor_path) if floor_path is not None else None
    grasps = clutter = None
    try:
        if grasps_path is not None:
            from graspme_bench.grasp.official import entry_grasps, read_grasp_report

            grasps = entry_grasps(*read_grasp_report(grasps_path))
        if clutter_path is not None:
            from graspme_bench.grasp.clutter_official import entry_clutter, read_clutter_report

            clutter = entry_clutter(*read_clutter_report(clutter_path))
    except GraspmeError as e:
        raise GraspmeError(f"not added: {e}") from None
    for r, what in ((report, "report"), (floor, "floor report")):
        if r is not None and r.get("metric_version") != METRIC_VERSION:
            raise GraspmeError(f"not added: the {what} is scored under metric version "
                               f"{r.get('metric_version')}, not {METRIC_VERSION}: score the predictions "
                               f"again")
    entry = make_entry(report, method, url, config, floor=floor, grasps=grasps, clutter=clutter)
    problems = check_entry(entry, official_digests(root))
    if problems:
        raise GraspmeError(f"not added: {problems[0]}")
    root = root or board_dir(writing=True)
    path = root / "entries" / f"{entry['split']}-{entry['subset']}-{slug(method)}.json"
    for given in (report_path, floor_path, grasps_path, clutter_path, predictions_path):
        if given is not None and Path(given).resolve() == path.resolve():
            raise GraspmeError(f"not added: the entry would be written over its own input {given}; "
                               f"keep the report elsewhere")
    keep(root, predictions)
    write_json_atomic(path, entry, sort_keys=True)
    return path


def check_entry(entry: dict, official: dict) -> list[str]:
    missing = [k for k in (*ENTRY_KEYS, "entry_sha256") if k not in entry]
    if missing:
        return [f"missing field {missing[0]!r}"]
    if entry["entry_sha256"] != _digest(entry):
        return ["its content does not match its entry_sha256 (edited by hand?)"]
    out = text_problems(entry)
    rep = entry["report"]
    version = entry["metric_version"]
    if version != METRIC_VERSION and version not in RETAINED_METRIC_VERSIONS:
        out.append(f"metric version {version} is not the scorer's {METRIC_VERSION}; re-score")
    if not isinstance(rep, dict) or rep.get("metric_version") != version:
        out.append("its metric version is not its report's")
    elif version == METRIC_VERSION and not _ranking_ok(rep.get("ranking")):
        out.append("the report lacks AP_manifold both ways (ranking): score it again")
    if entry["split"] not in SPLITS:
        return out + [f"unknown split {entry['split']!r}"]
    if entry["split_spec_sha256"] != get_split(entry["split"]).digest:
        out.append(f"scored against another splits/{entry['split']}.toml")
    key = f"{entry['split']}/{entry['subset']}"
    if not same_json(entry["seed"], 0) or official.get(key) != entry["dataset_sha256"]:
        out.append(f"not scored on the official {key} (seed 0, 512 px) ground truth{_partial(entry)}")
    if not isinstance(rep, dict) or set(METRIC_KEYS) - set(rep.get("metrics", {})):
        out.append("the report lacks metrics")
    elif rep.get("predictions", {}).get("sha256") != entry["predictions_sha256"] or \
            rep.get("dataset", {}).get("annotations_sha256") != entry["dataset_sha256"]:
        out.append("the digests disagree with the report")
    return out + _physical_problems(entry)


def _physical_problems(entry: dict) -> list[str]:
    """The grasp track's and the clutter figures' problems (grasp/official.py, clutter_official.py)."""
    from graspme_bench.grasp.clutter_official import clutter_problems
    from graspme_bench.grasp.official import grasps_problems

    return grasps_problems(entry) + clutter_problems(entry)


def _partial(entry: dict) -> str:
    """Why an entry is not on the official ground truth when it was scored on part of it."""
    rep = entry["report"] if isinstance(entry["report"], dict) else {}
    held = (rep.get("dataset") or {}).get("images")
    want = dict(get_split(entry["split"]).subsets).get(entry["subset"])
    if type(held) is not int or not want or held >= want:
        return ""
    return (f": its ground truth holds {held:,} of the official {want:,} scenes; make the whole subset "
            f"(`graspme-bench generate --split {entry['split']} --seed 0 --subset {entry['subset']}`) "
            f"and score on it")


def _ranking_ok(r) -> bool:
    return (isinstance(r, dict) and r.get("mode") == RANKED_MODE
            and all(k in r for k in ("AP_manifold_class_agnostic", "AP_manifold_per_class")))


def load_entries(root: Path | None = None) -> list[tuple[Path, dict]]:
    out = []
    for p in sorted(((root or board_dir()) / "entries").glob("*.json")):
        try:
            out.append((p, json.loads(p.read_bytes())))
        except ValueError:
            out.append((p, {}))
    return out


def check(root: Path | None = None, rescore_data: Path | None = None,
          log=lambda m: None, workers: int = 1) -> list[str]:
    """Problems of every entry; with `rescore_data` (a folder holding <split>/<subset> official
    data, or one dataset folder) the reproducible entries are also made and scored again."""
    official = official_digests(root)
    board = root or board_dir()
    problems = []
    for p, e in load_entries(root):
        found = check_entry(e, official)
        found = found or kept_problems(board, e)
        if not found and rescore_data is not None:
            sdir = find_subset(Path(rescore_data), e["split"], e["subset"])
            if sdir is None:
                log(f"{p.name}: not re-scored (no {e['split']}/{e['subset']} under {rescore_data})")
            else:
                found = rescore_entry(e, sdir, workers, board=board)
                log(f"{p.name}: re-scored on {sdir}: {'same numbers' if not found else found[0]}")
        problems += [f"{p.name}: {x}" for x in found]
    return problems + _check_planners(board, official, rescore_data, log, workers)


def published(root: Path | None = None) -> tuple[list[tuple[Path, dict]], list[tuple[Path, dict]], list[str]]:
    """The entries `render` and `site` publish: exactly those `check` accepts (its rules, without
    re-scoring), methods and planners; the rest are named in the third list ("file: why")."""
    from graspme_bench.planner_board import check_planner_entry, load_planner_entries

    board = root or board_dir()
    official = official_digests(root)
    methods, planners, left_out = [], [], []
    for p, e in load_entries(root):
        found = ["not JSON"] if not e else (check_entry(e, official) or kept_problems(board, e))
        (left_out.append(f"{p.name}: {found[0]}") if found else methods.append((p, e)))
    for p, e in load_planner_entries(board):
        found = ["not JSON"] if not e else check_planner_entry(e, official)
        (left_out.append(f"planners/{p.name}: {found[0]}") if found else planners.append((p, e)))
    return methods, planners, left_out


def _check_planners(root: Path, official: dict, rescore_data, log, workers: int) -> list[str]:
    """The grasp planners' entries (planner_board.py), re-run with --rescore where reproducible."""
    from graspme_bench.planner_board import check_planner_entry, load_planner_entries, rescore_planner

    problems = []
    for p, e in load_planner_entries(root):
        found = check_planner_entry(e, official)
        if not found and rescore_data is not None and "reproduce" in e:
            sdir = find_subset(Path(rescore_data), e["split"], e["subset"])
            if sdir is not None:
                found = rescore_planner(e, sdir, workers, log)
                log(f"planners/{p.name}: re-run on {sdir}: {'same numbers' if not found else found[0]}")
        problems += [f"planners/{p.name}: {x}" for x in found]
    return problems


def baseline_predictions(baseline: str, options: dict, subset_dir: Path) -> bytes:
    """The predictions file `graspme-bench baseline run` writes, as bytes."""
    from graspme_bench.baselines import registry
    from graspme_bench.io import dumps

    return dumps(registry.run(baseline, subset_dir, dict(options)))


def _score_bytes(data: bytes, subset_dir: Path, class_agnostic: bool) -> dict:
    import tempfile

    from graspme_bench.score.api import score_file

    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "predictions.json"
        p.write_bytes(data)
        return score_file(p, data=subset_dir, class_agnostic=class_agnostic, log=lambda m: None)


def _incomplete(entry: dict, subset_dir: Path) -> str | None:
    """Why `subset_dir` cannot be the entry's ground truth when it holds fewer scenes than the
    official subset: N of M, and the command that makes the whole subset."""
    from graspme_bench.dataset.layout import ANNOTATIONS

    try:
        n = len(json.loads((subset_dir / ANNOTATIONS).read_bytes()).get("images", []))
    except (OSError, ValueError):
        return None
    want = get_split(entry["split"]).subset_size(entry["subset"])
    if n >= want:
        return None
    return (f"{subset_dir} holds {n:,} of the {want:,} scenes of the official {entry['split']}/"
            f"{entry['subset']}: make the whole subset with `graspme-bench generate --split "
            f"{entry['split']} --seed 0 --subset {entry['subset']}` (it resumes) and check again")


def _reproduce_problem(entry: dict) -> str | None:
    r = entry.get("reproduce")
    if not isinstance(r, dict) or not isinstance(r.get("baseline"), str) or \
            not isinstance(r.get("options", {}), dict):
        return "reproduce must be {\"baseline\": NAME, \"options\": {...}}"
    return None


def entry_predictions(entry: dict, subset_dir: Path, board: Path) -> bytes:
    """The predictions an entry was scored on: its kept file, or a built-in baseline's made again
    on `subset_dir` (`reproduce`); checked against its predictions_sha256."""
    if "reproduce" not in entry:
        return read_kept(board, entry["predictions_sha256"])
    r = entry["reproduce"]
    data = baseline_predictions(r["baseline"], r.get("options", {}), subset_dir)
    if hashlib.sha256(data).hexdigest() != entry["predictions_sha256"]:
        raise GraspmeError(f"baseline {r['baseline']} makes other predictions than the ones scored")
    return data


def rescore_entry(entry: dict, subset_dir: Path, workers: int = 1, log=lambda m: None,
                  board: Path | None = None) -> list[str]:
    """Score an entry's predictions (kept, or a baseline's made again on `subset_dir`) again
    and, where the entry has grasp figures, run the official grasp protocol on them again."""
    if "reproduce" in entry and _reproduce_problem(entry):
        return [_reproduce_problem(entry)]
    digest = annotations_sha256(subset_dir)
    if digest != entry["dataset_sha256"]:
        incomplete = _incomplete(entry, subset_dir)
        return [incomplete or f"{subset_dir} is not the ground truth the entry was scored on"]
    try:
        data = entry_predictions(entry, subset_dir, board or board_dir())
    except GraspmeError as e:
        return [str(e)]
    report = _score_bytes(data, subset_dir, bool(entry["report"].get("class_agnostic")))
    for part in ("metrics", "ranking", "per_category"):
        if not same_json(report[part], entry["report"].get(part)):
            mine, theirs = report[part], entry["report"].get(part) or {}
            key = next((k for k in mine if not same_json(mine[k], theirs.get(k))), part)
            return [f"re-scored, {part} differ ({key}: {mine.get(key)} here, {theirs.get(key)} in the entry)"]
    if "grasps" in entry:
        mine = _grasps_bytes(data, subset_dir, workers, log)
        for k in ("objects", "matched", "figures"):
            if not same_json(mine[k], entry["grasps"].get(k)):
                theirs = entry["grasps"].get(k)
                return [f"grasp protocol re-run, {k} differ ({mine[k]} here, {theirs} in the entry)"]
    if "clutter" in entry and "reproduce" in entry:  # a trained method's plugin and weights are its own
        r = entry["reproduce"]
        mine = _clutter_of(r["baseline"], r.get("options", {}), subset_dir, workers, log)
        for k in ("objects", "attempts", "figures"):
            if not same_json(mine[k], entry["clutter"].get(k)):
                theirs = entry["clutter"].get(k)
                return [f"clutter re-run, {k} differ ({mine[k]} here, {theirs} in the entry)"]
    return []


def _clutter_of(baseline: str, options: dict, subset_dir: Path, workers: int = 1, log=lambda m: None) -> dict:
    """The clutter field of a baseline: the official clutter protocol run with it."""
    from graspme_bench.grasp.clutter_official import entry_clutter, official_clutter_of

    return entry_clutter(*official_clutter_of(baseline, options, subset_dir, workers, log))


def _grasps_bytes(data: bytes, subset_dir: Path, workers: int = 1, log=lambda m: None) -> dict:
    """The grasp track's field for predictions `data`: grasp-eval --official run on them."""
    from graspme_bench.grasp.official import entry_grasps, official_report_of

    return entry_grasps(*official_report_of(data, subset_dir, workers, log))


def remake_baseline_entries(data: Path, root: Path | None = None, log=_log.info, grasps: bool = True,
                            workers: int = 1, clutter: bool = True, keep: bool = False) -> list[Path]:
    """(Re)write the oracle, random and axis entries of every official test subset found in
    `data`, with their grasp figures (the official grasp protocol) unless `grasps` is False and
    their clutter figures unless `clutter` is False. `keep`: an entry's grasp and clutter figures
    are kept, not run again, where its predictions and the protocols' versions are unchanged."""
    root = root or board_dir(writing=True)
    written = []
    for split in SPLITS:
        sdir = find_subset(Path(data), split, "test")
        if sdir is None:
            log(f"{split}/test: not under {data}; its entries are left as they are")
            continue
        for method, baseline, options, config in BASELINE_ENTRIES:
            path = root / "entries" / f"{split}-test-{slug(method)}.json"
            preds = baseline_predictions(baseline, options, sdir)
            report = _score_bytes(preds, sdir, False)
            old = _kept(path, hashlib.sha256(preds).hexdigest()) if keep else {}
            g = (old.get("grasps") or _grasps_bytes(preds, sdir, workers, log)) if grasps else None
            c = (old.get("clutter") or _clutter_of(baseline, options, sdir, workers, log)) \
                if clutter else None
            entry = make_entry(report, method, config=config,
                               reproduce={"baseline": baseline, "options": options}, grasps=g, clutter=c)
            problems = check_entry(entry, official_digests(root))
            if problems:
                raise GraspmeError(f"{split}/test {method}: {problems[0]}")
            write_json_atomic(path, entry, sort_keys=True)
            written.append(path)
            log(f"wrote {path}")
    return written


def _floor_again(entry: dict, predictions: bytes, subset_dir: Path) -> dict | None:
    """The floor's report made again: random keypoints (seed 0) in the boxes of the entry's
    predictions, scored alike; refused when those are not the floor's predictions."""
    import tempfile

    if "floor" not in entry:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        boxes = Path(tmp) / "predictions.json"
        boxes.write_bytes(predictions)
        data = baseline_predictions("random", {"seed": 0, "boxes": boxes}, subset_dir)
    if hashlib.sha256(data).hexdigest() != (entry["floor"] or {}).get("predictions_sha256"):
        raise GraspmeError("its floor cannot be made again (random keypoints, seed 0, in its boxes give "
                           "other predictions than the floor's)")
    return _score_bytes(data, subset_dir, bool(entry["report"].get("class_agnostic")))


def rescore(data: Path, root: Path | None = None, log=_log.info, workers: int = 1) -> list[Path]:
    """Score every entry again, under the present metric, from the predictions it was scored on
    (kept in leaderboard/predictions/, or a built-in baseline's made again) on the official
    subsets under `data`, and rewrite the entries whose report changed: the report, the floor
    (made again from the entry's boxes), the grasp figures run again where the grasp protocol
    changed (else kept: they read the predictions, not the metric), the clutter figures kept
    (a trained method's plugin and weights are not the board's to run; the baselines' are run
    again where their protocol changed). Method, url, config, date and timings stay."""
    from graspme_bench.grasp.clutter_official import clutter_problems
    from graspme_bench.grasp.official import grasps_problems

    root = root or board_dir(writing=True)
    written = []
    for path, e in load_entries(root):
        sdir = find_subset(Path(data), e.get("split"), e.get("subset"))
        if sdir is None:
            raise GraspmeError(f"{path.name}: no official {e.get('split')}/{e.get('subset')} under {data}: "
                               f"generate it (`graspme-bench generate --split {e.get('split')} --seed 0 "
                               f"--subset {e.get('subset')}`)")
        if annotations_sha256(sdir) != e.get("dataset_sha256"):
            raise GraspmeError(f"{path.name}: " + (_incomplete(e, sdir) or f"{sdir} is not its ground truth"))
        try:
            preds = entry_predictions(e, sdir, root)
            report = _score_bytes(preds, sdir, bool(e["report"].get("class_agnostic")))
            floor = _floor_again(e, preds, sdir)
        except GraspmeError as err:
            raise GraspmeError(f"{path.name}: {err}") from None
        if all(same_json(report.get(k), e["report"].get(k)) for k in
               ("metric_version", "metrics", "ranking", "per_category", "operating_point")):
            log(f"{path.name}: unchanged")
            continue
        grasps = e.get("grasps")
        if grasps is not None and grasps_problems(e):
            grasps = _grasps_bytes(preds, sdir, workers, log)
        clutter = e.get("clutter")
        if clutter is not None and clutter_problems(e) and "reproduce" in e:
            r = e["reproduce"]
            clutter = _clutter_of(r["baseline"], r.get("options", {}), sdir, workers, log)
        new = make_entry(report, e["method"], e.get("url", ""), e.get("config", ""), date=e.get("date"),
                         reproduce=e.get("reproduce"), floor=floor, timings=e.get("timings"),
                         grasps=grasps, clutter=clutter)
        problems = check_entry(new, official_digests(root))
        if problems:
            raise GraspmeError(f"{path.name}: re-scored, but {problems[0]}")
        write_json_atomic(path, new, sort_keys=True)
        written.append(path)
        log(f"{path.name}: re-scored under metric {METRIC_VERSION} "
            f"(AP_manifold class-agnostic {ranked(e['report'])} -> {ranked(report)})")
    return written


def _kept(path: Path, predictions_sha256: str) -> dict:
    """The grasp and clutter fields of the entry at `path` that hold for these predictions and
    the present protocols (an empty dict: none)."""
    from graspme_bench.grasp.clutter_official import clutter_problems
    from graspme_bench.grasp.official import grasps_problems

    try:
        e = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return {}
    if not isinstance(e, dict) or e.get("predictions_sha256") != predictions_sha256:
        return {}
    out = {}
    if "grasps" in e and not grasps_problems(e):
        out["grasps"] = e["grasps"]
    if "clutter" in e and not clutter_problems(e):
        out["clutter"] = e["clutter"]
    return out


# The ranked figure and the other mode beside it (report["ranking"]), then the report's metrics
# in the mode it was scored in (the "scored" column).
RANK_COLUMNS = [("AP_manifold_class_agnostic", "AP<sup>manifold</sup> class-agnostic (ranked)"),
                ("AP_manifold_per_class", "AP<sup>manifold</sup> per class")]
COLUMNS = [("AP_bb", "AP<sup>bb</sup>"), ("AP_segm", "AP<sup>segm</sup>"), ("AP_kp", "AP<sup>kp</sup>"),
           ("AP_kp_sym", "AP<sup>kp</sup><sub>sym</sub>"), ("IoU_clip", "IoU<sub>clip</sub>"),
           ("IoU_full", "IoU<sub>full</sub>"), ("mDist", "mDist (px)"), ("mDist_sym", "mDist<sub>sym</sub>"),
           ("mDist_paper", "mDist<sub>paper</sub>"),
           ("matched", "matched %")]


def _fmt(m: dict, key: str) -> str:
    v = m.get(key)
    if v is None:
        return "–"
    std = m.get(f"{key}_std")
    return f"{v:.1f} ± {std:.1f}" if std is not None else f"{v:.1f}"


def ranked(report: dict) -> float | None:
    """The figure a table ranks by: AP_manifold in the ranked mode (None for an entry of an
    earlier metric version, which has none)."""
    return (report.get("ranking") or {}).get(f"AP_manifold_{RANKED_MODE}")


def _cells(report_like: dict) -> list[str]:
    rank = report_like.get("ranking") or {}
    return [_fmt(rank, k) for k, _ in RANK_COLUMNS] + [_fmt(report_like["metrics"], k) for k, _ in COLUMNS]


def scored_mode(e: dict) -> str:
    mode = "class-agnostic" if e["report"].get("class_agnostic") else "per class"
    return mode if e["metric_version"] == METRIC_VERSION else f"{mode}, metric {e['metric_version']}"


def ranked_rows(rows: list[dict]) -> list[dict]:
    """A split's entries in table order: this metric version's first, by the ranked figure."""
    return sorted(rows, key=lambda e: (e["metric_version"] != METRIC_VERSION, -(ranked(e["report"]) or -1),
                                       -(e["report"]["metrics"].get("AP_manifold") or -1), e["method"]))


def render(root: Path | None = None, log=_log.warning) -> Path:
    """Write README.md and the charts of the entries `check` accepts (the others are logged, left out)."""
    from graspme_bench.planner_board import planner_rows

    root = root or board_dir(writing=True)
    methods, planner_pairs, left_out = published(root)
    for why in left_out:
        log(f"left out (`leaderboard check` refuses it): {why}")
    entries = [e for _, e in methods]
    planners = [e for _, e in planner_pairs]
    lines = ["# graspme-bench leaderboard", "",
             "Scores on the official test subsets (seed 0, 512 x 512), made with `graspme-bench score`",
             f"(metric version {METRIC_VERSION}; docs/METRICS.md). Every table is ranked by",
             "AP<sup>manifold</sup> class-agnostic, the benchmark's headline: each detection's object",
             "decided once by its mask (or box), the grasp manifold's IoU deciding at each threshold",
             "whether it is a true positive, so no score threshold and no added detection can raise it.",
             "Every entry is scored both ways; AP<sup>manifold</sup> per class stands beside it, and the",
             "other columns are in the mode the entry was scored in (\"scored\"). Rows marked",
             "\"metric 1.2\" were scored under metric 1.2 and their predictions not kept: shown below,",
             "not ranked (their AP<sup>manifold</sup> was 1.2's, which added detections could raise).",
             "\"–\": not reported (the Random rows use the ground truth's boxes, so their AP<sup>bb</sup>",
             "says nothing; no masks, no AP<sup>segm</sup>). A random row in a detector's own boxes",
             "(`baseline run random --boxes PREDS`) is the fair floor for it.",
             "Add a method: `graspme-bench score preds.json --split part --subset test --json report.json`,",
             "then `graspme-bench leaderboard add report.json --predictions preds.json --method",
             "\"My model\"` and",
             "`graspme-bench leaderboard render`; `graspme-bench leaderboard check` re-validates every",
             "entry.",
             "The grasp columns are the grasp track (docs/GRASPING.md): `graspme-bench grasp-eval",
             "preds.json --official --json grasps.json` on the same predictions (the first 100 test",
             "scenes, 2 grasps an object, seed 0, top-down) and `leaderboard add ... --grasps grasps.json`.",
             "Held % over all objects in view counts an object no prediction matches as failed grasps",
             "(the robot's view); over the matched objects alone beside it; the truth's manifolds (the",
             "ceiling) and random points in the true boxes (the floor) on all the same objects; 95 %",
             "intervals over objects. \"–\": no grasp run recorded.",
             "Clearing the table (docs/GRASPING.md): `graspme-bench clutter PLUGIN --data D --subset test",
             "--scenes 50 --json clutter.json` and `leaderboard add ... --clutter clutter.json`; the first",
             "50 test scenes cleared one grasp at a time: GSR (attempts that took an object away), DR",
             "(objects taken away), attempts per object, 95 % intervals over scenes.", ""]
    for split in SPLITS:
        rows = [e for e in entries if e["split"] == split]
        lines += [f"## {split}", ""]
        if not rows:
            lines += ["No entries yet.", *planner_rows(planners, split), ""]
            continue
        rows = ranked_rows(rows)
        lines.append("| method | subset | " + " | ".join(c for _, c in RANK_COLUMNS + COLUMNS + GRASP_COLUMNS)
                     + " | scored | config | date |")
        lines.append("|" + " --- |" * (len(RANK_COLUMNS) + len(COLUMNS) + len(GRASP_COLUMNS) + 5))
        for e in rows:
            name = md_name(e["method"], e["url"])
            lines.append(f"| {name} | {md_text(str(e['subset']))} | "
                         + " | ".join(_cells(e["report"]) + grasp_cells(e))
                         + f" | {scored_mode(e)} | {md_text(e['config']) or '-'} "
                         f"| {md_text(str(e['date']))} |")
            if "floor" in e:  # the fair floor, just under the method it is the floor of
                cells = _cells(e["floor"]) + ["–"] * len(GRASP_COLUMNS)
                lines.append(f"| ↳ random keypoints in its boxes | {e['subset']} | " + " | ".join(cells)
                             + f" | {scored_mode(e)} | `baseline run random --boxes` on its predictions | "
                             f"{e['date']} |")
        lines += planner_rows(planners, split)
        cl = clutter_rows(rows, md_text)
        if cl:
            lines += ["", f"Clearing the table ({split}, the first 50 test scenes):", "",
                      "| method | scenes | objects | " + " | ".join(c for _, c in CLUTTER_COLUMNS) + " |",
                      "|" + " --- |" * (3 + len(CLUTTER_COLUMNS))]
            lines += ["| " + " | ".join(r) + " |" for r in cl]
        chart = root / f"{split}.png"
        write_bytes_atomic(chart, bar_chart(rows))
        lines += ["", f"![{split}]({chart.name})", ""]
    out = root / "README.md"
    write_bytes_atomic(out, "\n".join(lines).encode() + b"\n")
    return out


def chart_label(name: str, width: int = 30, lines: int = 4) -> list[str]:
    """A method's name under its bars: wrapped at spaces (a word longer than a line is cut where
    it must be), at most `lines` lines, the last ending in "..." when the name goes on."""
    import textwrap

    out = textwrap.wrap(name, width, break_long_words=True, break_on_hyphens=False) or [""]
    if len(out) > lines:
        out = out[:lines]
        out[-1] = out[-1][:width - 3].rstrip() + "..."
    return out


def bar_chart(rows: list[dict]) -> bytes:
    """Grouped bars of AP_manifold (ranked: class-agnostic; 0 for an entry of an earlier metric
    version), AP_kp, AP_kp_sym, IoU_clip, AP_segm and the grasps held over all objects (no bar
    where no grasp run is recorded) per method (0-100)."""
    import io

    keys = [("AP_manifold", (214, 39, 40)), ("AP_kp", (31, 119, 180)), ("AP_kp_sym", (255, 127, 14)),
            ("IoU_clip", (44, 160, 44)), ("AP_segm", (148, 103, 189)), ("grasps held", (140, 86, 75))]
    bar, gap, left, top, height = 22, 70, 60, 34, 200
    width = left + len(rows) * (len(keys) * bar + gap) + 20
    img = Image.new("RGB", (max(width, 40 + 100 * len(keys)), top + height + 60), (255, 255, 255))
    d = ImageDraw.Draw(img)
    for y in range(0, 101, 25):
        yy = top + height - y * height / 100
        d.line((left - 4, yy, img.width - 10, yy), fill=(225, 225, 225))
        d.text((left - 30, yy - 6), str(y), fill=(0, 0, 0))
    x = left + gap // 2
    for e in rows:
        held = (((e.get("grasps") or {}).get("figures") or {}).get("held_all") or {}).get("held")
        m = dict(e["report"]["metrics"], AP_manifold=ranked(e["report"]), **{"grasps held": held})
        for j, (k, color) in enumerate(keys):
            if k == "grasps held" and held is None:
                continue
            v = m.get(k) or 0.0
            d.rectangle((x + j * bar, top + height - v * height / 100, x + (j + 1) * bar - 2, top + height),
                        fill=color)
        for line_no, line in enumerate(chart_label(e["method"])):  # under its bars, whole words
            d.text((x, top + height + 6 + 12 * line_no), line, fill=(0, 0, 0))
        x += len(keys) * bar + gap
    for j, (k, color) in enumerate(keys):
        d.rectangle((left + j * 100, 10, left + j * 100 + 10, 20), fill=color)
        d.text((left + j * 100 + 14, 9), k, fill=(0, 0, 0))
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=True)
    return buf.getvalue()
