"""`graspme-bench clutter`: can a method clear the table, one grasp at a time?

Each scene is rebuilt from the index and rendered with its own camera (clutter_world.py); the
plugin's per-image hook predicts on that image; the best-scored prediction with keypoints (of
equal best scores, one drawn) gives one grasp (a point drawn on its manifold, lifted with the
image's depth and put down as the grasp track puts it down: geometry.py); the grasp is
executed; what it lifted is taken away, the rest settle, and the scene is rendered again. A
scene ends when the table is clear, after MAX_FAILURES failed attempts in a row, after
ATTEMPTS_PER_OBJECT attempts per object it began with, or when the plugin predicts nothing.

Figures: grasp success rate (GSR: attempts that lifted an object / attempts), declutter rate
(DR: objects taken away by grasps / objects), and attempts per object (attempts / objects),
overall and per category (an attempt's category is that of the object under its pixel), each
with a 95 % interval resampling scenes (a scene's attempts depend on one another).

Deterministic: the point of attempt a of scene s is drawn from SeedSequence([seed, s, a, 20]),
every step starts in a fresh world, and scenes are independent, so the report is the same to
the byte whatever the worker count or the order the scenes are run in.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from graspme_bench.baselines import registry
from graspme_bench.baselines.observation import Observation
from graspme_bench.errors import GraspmeError
from graspme_bench.grasp import clutter_world as world
from graspme_bench.grasp.evaluate import BOOTSTRAP
from graspme_bench.grasp.geometry import APPROACHES, MIN_HEIGHT, Camera, depth_at, grasp_pose, sample_in_image
from graspme_bench.grasp.gripper import DEFAULT
from graspme_bench.processes import results_in_order, worker_pool
from graspme_bench.progress import Progress

_log = logging.getLogger(__name__)

CLUTTER_VERSION = "1.0"
MAX_FAILURES = 3  # failed attempts in a row that end a scene
ATTEMPTS_PER_OBJECT = 2  # a scene ends after this many attempts per object it began with
OFFICIAL = {"scenes": 50, "seed": 0, "approach": "top"}  # the docs' tables and leaderboard entries
STOPS = ("clear", "failures", "attempts", "nothing predicted")


def _rng(*key: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(list(key))))


# -- the scenes ------------------------------------------------------------------------------

def scene_jobs(subset_dir: Path, indices: list[int]) -> tuple[dict, list[tuple]]:
    """The subset's facts (split, digest, categories) and one job per scene index: its stage
    (camera, light, table) and its objects as the index records them."""
    from graspme_bench.dataset.layout import OBJECTS_INDEX
    from graspme_bench.dataset.writer import read_index
    from graspme_bench.objects.catalog import default_catalog
    from graspme_bench.objects.instance import build_instance
    from graspme_bench.score.groundtruth import load_ground_truth
    from graspme_bench.sim.physics import Pose
    from graspme_bench.specs.registry import get_split

    gt = load_ground_truth(subset_dir)
    if gt.split is None:
        raise GraspmeError(f"{subset_dir} has no dataset.json beside it naming its split "
                           "(generate writes it)")
    spec = get_split(gt.split)
    rows = {r["index"]: r for r in read_index(subset_dir)}
    n = len(rows)
    bad = [i for i in indices if i not in rows]
    if bad:
        raise GraspmeError(f"scene {bad[0]} is beyond the subset: {subset_dir} has {n} scenes (0-{n - 1})")
    cat = default_catalog()
    defs = {name: cat[name] for name in spec.objects}
    wanted = set(indices)
    pieces: dict[int, list] = {}
    for o in read_index(subset_dir, OBJECTS_INDEX):
        if o["scene_index"] in wanted:
            inst = build_instance(cat[o["type"]], json.loads(o["params"]))
            pieces.setdefault(o["scene_index"], []).append(world.Piece(
                int(o["instance_id"]), o["type"], int(o["category_id"]), inst, tuple(o["rgba"]),
                Pose(tuple(o["position"]), tuple(o["orientation"]))))
    cats = sorted(gt.coco["categories"], key=lambda c: c["id"])
    jobs = []
    for i in indices:
        image = gt.images[int(rows[i]["image_id"])]
        stage = world.stage_of(image, rows[i], defs, cats, gt.num_keypoints, spec.scene)
        jobs.append((i, stage, tuple(pieces.get(i, []))))
    facts = {"split": gt.split, "subset": gt.subset, "annotations_sha256": gt.digest, "scenes_in_subset": n,
             "categories": cats}
    return facts, jobs


# -- one scene -------------------------------------------------------------------------------

def _records(out, obs: Observation, present: set[int], removed: dict[int, int], name: str) -> list[dict]:
    """The hook's answer checked: a list of records with a known category, a finite score and
    (where given) 3K finite keypoint values; a record naming an object must name one on the
    table. One line for the first that breaks a rule."""
    where = f"{name}: scene {obs.scene_index}, attempt {obs.attempt}"
    if not isinstance(out, list):
        raise GraspmeError(f"{where}: the per-image hook returned {type(out).__name__}, "
                           "not a list of records")
    cats = {c["id"] for c in obs.categories}
    K = len(obs.categories[0]["keypoints"]) if obs.categories else 0
    for j, r in enumerate(out):
        if not isinstance(r, dict):
            raise GraspmeError(f"{where}: record {j} is {type(r).__name__}, not an object")
        cid, score = r.get("category_id"), r.get("score")
        if isinstance(cid, bool) or not isinstance(cid, int) or cid not in cats:
            raise GraspmeError(f"{where}: record {j} has category_id {cid!r}, not one of the subset's")
        if isinstance(score, bool) or not isinstance(score, (int, float)) or not math.isfinite(score):
            raise GraspmeError(f"{where}: record {j} has score {score!r}, not a finite number")
        kp = r.get("keypoints")
        if kp is not None and (not isinstance(kp, (list, tuple)) or len(kp) != 3 * K or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in kp)):
            raise GraspmeError(f"{where}: record {j}'s keypoints are not {3 * K} finite numbers")
        iid = r.get("instance_id")
        if iid is not None and iid not in present:
            gone = (f"taken away at attempt {removed[iid]}" if iid in removed
                    else "not on the table")
            raise GraspmeError(f"{where}: record {j} is a prediction for object {iid!r}, which is {gone}")
    return out


def _best(records: list[dict], rng: np.random.Generator) -> dict | None:
    """The best-scored record with keypoints; among equal best scores one drawn with the
    attempt's generator (the oracle scores every object 1: it does not always try the first)."""
    with_kp = [r for r in records if r.get("keypoints") is not None]
    if not with_kp:
        return None
    top = max(r["score"] for r in with_kp)
    ties = [r for r in with_kp if r["score"] == top]
    return ties[int(rng.integers(len(ties)))] if len(ties) > 1 else ties[0]


def plan_grasp(best: dict, obs: Observation, rng: np.random.Generator, approach: str):
    """(grasp pose or None, the pixel or None): one point drawn on the record's manifold inside
    the image, put down as the grasp track puts one down; None where no point of the manifold is
    in the image or nothing but the far plane or the table is under its pixel."""
    cat = next(c for c in obs.categories if c["id"] == best["category_id"])
    k = int(cat.get("num_object_keypoints", len(cat["keypoints"])))
    pts = np.asarray(best["keypoints"], float).reshape(-1, 3)[:k, :2]
    w, h = int(obs.image["width"]), int(obs.image["height"])
    uvs, dirs = sample_in_image(pts, cat.get("manifold", "line"), 1, rng, w, h)
    if not len(uvs):
        return None, None
    cam = Camera(np.asarray(obs.image["K"], float), np.asarray(obs.image["world_to_camera"], float))
    z = depth_at(obs.depth, uvs)
    uv = [round(float(v), 2) for v in uvs[0]]
    if z[0] >= float(obs.image["far"]) * 0.999 or cam.lift(uvs, z)[0, 2] <= MIN_HEIGHT:
        return None, uv
    return grasp_pose(cam, uvs[0], dirs[0], float(z[0]), approach, gripper=DEFAULT, depth_image=obs.depth), uv


def clear_scene(predict: Callable[[Observation], list], sim, job: tuple, seed: int, approach: str,
                name: str) -> dict:
    """Clear one scene; its record (every attempt, what was taken away, why it ended)."""
    index, stage, pieces = job
    n0 = len(pieces)
    cat_name = {c["id"]: c["name"] for c in stage.categories}
    kind = {p.instance_id: cat_name[p.category_id] for p in pieces}
    attempts: list[dict] = []
    removed: dict[int, int] = {}
    fell: dict[int, int] = {}
    in_row = 0
    while True:
        a = len(attempts)
        if not pieces:
            stop = "clear"
        elif in_row >= MAX_FAILURES:
            stop = "failures"
        elif a >= ATTEMPTS_PER_OBJECT * n0:
            stop = "attempts"
        else:
            stop = None
        if stop:
            break
        obs, inst = world.observe(sim, stage, pieces, index, a)
        records = _records(predict(obs), obs, {p.instance_id for p in pieces}, removed, name)
        rng = _rng(seed, index, a, 20)
        best = _best(records, rng)
        if best is None:
            stop = "nothing predicted"
            break
        grasp, uv = plan_grasp(best, obs, rng, approach)
        target = None
        if uv is not None:
            c, r = int(math.floor(uv[0])), int(math.floor(uv[1]))
            target = int(inst[min(max(r, 0), inst.shape[0] - 1), min(max(c, 0), inst.shape[1] - 1)]) or None
        rec = {"attempt": a, "predictions": len(records), "score": round(float(best["score"]), 6),
               "uv": uv, "target": target, "target_category": kind.get(target)}
        if grasp is None:
            rec.update(success=False, collided=False, no_surface=True, held=[], fell=[])
        else:
            res = world.attempt(sim, stage, pieces, grasp)
            pieces = res.pieces
            removed.update({i: a for i in res.held})
            fell.update({i: a for i in res.fell})
            rec.update(success=bool(res.held), collided=res.collided, no_surface=False,
                       held=list(res.held), fell=list(res.fell))
        in_row = 0 if rec["success"] else in_row + 1
        attempts.append(rec)
    per_cat: dict[str, int] = {}
    for c in kind.values():
        per_cat[c] = per_cat.get(c, 0) + 1
    return {"index": index, "image_id": int(stage.image["id"]), "objects": n0,
            "objects_per_category": dict(sorted(per_cat.items())),
            "removed": {str(i): kind[i] for i in sorted(removed)},
            "fell": {str(i): kind[i] for i in sorted(fell)},
            "left": {str(p.instance_id): kind[p.instance_id] for p in pieces},
            "stop": stop, "attempts": attempts}


# -- workers ---------------------------------------------------------------------------------

_WORKER: dict = {}


def _start_worker(plugin, subset_dir: str, options: dict) -> None:
    """Once per process: the plugin's per-image predictor (a model loads here) and a simulator."""
    from graspme_bench.sim.physics import Simulator

    p = registry.get(plugin) if isinstance(plugin, str) else plugin
    _WORKER["predict"] = registry.image_predictor(p, Path(subset_dir), options)
    _WORKER["name"] = p.name
    if "sim" not in _WORKER:
        _WORKER["sim"] = Simulator(renderer="tiny")


def _worker_scene(args: tuple) -> dict:
    job, seed, approach = args
    return clear_scene(_WORKER["predict"], _WORKER["sim"], job, seed, approach, _WORKER["name"])


# -- the figures -----------------------------------------------------------------------------

def _counts(scene: dict, category: str | None) -> tuple[int, int, int, int]:
    """(attempts, successes, objects, removed) of one scene, of one category or all."""
    tries = [t for t in scene["attempts"] if category is None or t["target_category"] == category]
    objects = scene["objects"] if category is None else scene["objects_per_category"].get(category, 0)
    removed = len(scene["removed"]) if category is None else \
        sum(1 for c in scene["removed"].values() if c == category)
    return len(tries), sum(t["success"] for t in tries), objects, removed


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.maximum(den, 1), np.nan)


def summarize(scenes: list[dict], category: str | None, rng: np.random.Generator) -> dict:
    """GSR, DR and attempts per object over `scenes` (of one category or all), with 95 %
    percentile intervals resampling the scenes."""
    c = np.array([_counts(s, category) for s in scenes], dtype=np.int64).reshape(-1, 4)
    c = c[(c[:, 0] > 0) | (c[:, 2] > 0)]  # the scenes this category takes part in
    att, suc, obj, rem = (c[:, j] for j in range(4))
    fig = {"scenes": int(len(c)), "objects": int(obj.sum()), "attempts": int(att.sum()),
           "successes": int(suc.sum()), "removed": int(rem.sum())}
    if not len(c):
        return fig
    idx = rng.integers(0, len(c), size=(BOOTSTRAP, len(c)))
    for key, num, den in (("gsr", suc, att), ("dr", rem, obj), ("attempts_per_object", att, obj)):
        value = float(num.sum() / den.sum()) if den.sum() else None
        fig[key] = None if value is None else round(value, 6)
        boot = _ratio(num[idx].sum(axis=1), den[idx].sum(axis=1))
        boot = boot[~np.isnan(boot)]
        fig[f"{key}_ci95"] = None if value is None or not len(boot) else \
            [round(float(v), 4) for v in np.percentile(boot, [2.5, 97.5])]
    return fig


def figures(scenes: list[dict], categories: list[dict], seed: int) -> dict:
    overall = summarize(scenes, None, _rng(seed, 21, 0))
    overall["fell"] = sum(len(s["fell"]) for s in scenes)
    overall["stops"] = {k: sum(s["stop"] == k for s in scenes) for k in STOPS}
    per = {}
    for c in categories:
        f = summarize(scenes, c["name"], _rng(seed, 21, c["id"]))
        if f["scenes"]:
            per[c["name"]] = f
    return {"overall": overall, "per_category": per}


# -- the run ---------------------------------------------------------------------------------

def _plain(options: dict) -> dict:
    return {k: str(v) if isinstance(v, Path) else v for k, v in sorted(options.items())}


def _files(options: dict) -> dict:
    """The SHA-256 of every file an option names (a model's weights): what ties a report to them."""
    import hashlib

    return {k: hashlib.sha256(Path(v).read_bytes()).hexdigest() for k, v in sorted(options.items())
            if isinstance(v, Path) and Path(v).is_file()}


def settings(seed: int, approach: str) -> dict:
    """The protocol's settings as a report records them."""
    return {"seed": seed, "approach": approach, "max_failures_in_a_row": MAX_FAILURES,
            "attempts_per_object": ATTEMPTS_PER_OBJECT, "settle_max_s": world.SETTLE_MAX_STEPS / 240,
            "gripper": DEFAULT.to_dict()}


def clutter(plugin, subset_dir: Path, *, scenes: int = OFFICIAL["scenes"], indices: list[int] | None = None,
            options: dict | None = None, seed: int = OFFICIAL["seed"], approach: str = OFFICIAL["approach"],
            workers: int = 1, progress: bool = False, log: Callable[[str], None] = _log.info) -> dict:
    """The clutter report (a JSON-able dict without timings: the same inputs give the same bytes)
    over the first `scenes` scenes of the subset, or the scene `indices` in the order given."""
    from graspme_bench.baselines.options import resolve
    from graspme_bench.dataset.layout import MERGED

    subset_dir = Path(subset_dir)
    if approach not in APPROACHES:
        raise GraspmeError(f"unknown approach {approach!r}; known: {', '.join(APPROACHES)}")
    for f in MERGED:
        if not (subset_dir / f).is_file():
            raise GraspmeError(f"no {f} in {subset_dir}: give a subset folder made by generate")
    p = registry.get(plugin) if isinstance(plugin, str) else plugin
    registry.require_image_hook(p)
    opts = resolve(registry.run_options(p), options, f"baseline {p.name}")
    if indices is None:
        from graspme_bench.dataset.writer import read_index

        n = len(read_index(subset_dir))
        if scenes > n:
            raise GraspmeError(f"--scenes {scenes}: {subset_dir} has {n} scenes")
        indices = list(range(scenes))
    facts, jobs = scene_jobs(subset_dir, list(indices))
    bar = Progress(len(jobs), "clutter", unit="scenes", enabled=progress)
    done: list[dict] = []
    args = [(job, seed, approach) for job in jobs]
    if workers > 1 and len(jobs) > 1:
        with worker_pool(min(workers, len(jobs)), _start_worker, (plugin, str(subset_dir), opts)) as ex:
            for res in results_in_order(ex, _worker_scene, args):
                done.append(res)
                bar.update()
    else:
        _start_worker(p, str(subset_dir), opts)
        for a in args:
            done.append(_worker_scene(a))
            bar.update()
    done.sort(key=lambda s: s["index"])
    report = {
        "clutter_version": CLUTTER_VERSION,
        "plugin": {"name": p.name, "options": _plain(opts), "files_sha256": _files(opts)},
        "ground_truth": {k: facts[k] for k in ("split", "subset", "annotations_sha256")} | {
            "scenes": [s["index"] for s in done]},
        "settings": settings(seed, approach),
        **figures(done, facts["categories"], seed),
        "scenes": done,
    }
    o = report["overall"]
    log(f"{len(done)} scenes, {o['objects']} objects: {o['attempts']} attempts, {o['removed']} taken away, "
        f"{o['fell']} fell off")
    return report


def table(report: dict) -> str:
    """GSR, DR and attempts per object, overall and per category, with their intervals."""
    def pct(f, key):
        v, ci = f.get(key), f.get(f"{key}_ci95")
        if v is None:
            return f"{'-':>6} {'':>13}"
        return f"{100 * v:>6.1f} {f'{100 * ci[0]:.1f}-{100 * ci[1]:.1f}':>13}"

    def per_obj(f):
        v, ci = f.get("attempts_per_object"), f.get("attempts_per_object_ci95")
        return f"{'-':>5} {'':>11}" if v is None else f"{v:>5.2f} {f'{ci[0]:.2f}-{ci[1]:.2f}':>11}"

    lines = [f"{'':<12} {'scenes':>6} {'objects':>7} {'tries':>6} {'GSR %':>6} {'95 % interval':>13} "
             f"{'DR %':>6} {'95 % interval':>13} {'tries/obj':>5} {'interval':>11}"]
    for name, f in [("all", report["overall"]), *report["per_category"].items()]:
        lines.append(f"{name:<12} {f['scenes']:>6} {f['objects']:>7} {f['attempts']:>6} {pct(f, 'gsr')} "
                     f"{pct(f, 'dr')} {per_obj(f)}")
    stops = report["overall"]["stops"]
    lines.append("scenes ended: " + ", ".join(f"{k} {v}" for k, v in stops.items()))
    return "\n".join(lines)
