"""`grasp-eval`: try grasps sampled from predicted manifolds on the rebuilt scenes.

For every ground-truth object of the chosen scenes whose true manifold is in view, N points are
sampled along three manifolds of that object: the prediction's that the scorer's matching pairs
with it (an object no prediction with keypoints matches gets N failed grasps: a robot grasps
nothing there), the ground truth's (the ceiling) and the random baseline's (k keypoints uniform
in the ground-truth box: the floor). Rates are given over all those objects (the robot's view)
and over the matched objects alone, each method on the same objects.
Each point becomes one grasp trial (geometry.py, trial.py). The random numbers of object o of
image i for method m come from SeedSequence([seed, i, o, m]), and every trial starts in a fresh
world, so the report depends on the seed alone (not on workers, order, or the other methods'
trials). Intervals resample objects (an object's grasps succeed or fail together).
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspme_bench.baselines.random_keypoints import points_in_box
from graspme_bench.dataset.layout import MERGED, read_image, scene_index
from graspme_bench.errors import GraspmeError
from graspme_bench.grasp.geometry import (
    APPROACHES,
    FREE_MARGIN,
    INWARD,
    MAX_SHIFT,
    MIN_HEIGHT,
    TABLE_CLEARANCE,
    Camera,
    GraspPose,
    depth_at,
    grasp_pose,
    in_view,
    sample_in_image,
)
from graspme_bench.grasp.gripper import DEFAULT
from graspme_bench.grasp.trial import GraspScene, scene_objects
from graspme_bench.processes import results_in_order, worker_pool
from graspme_bench.progress import Progress
from graspme_bench.score.groundtruth import load_ground_truth
from graspme_bench.score.manifold import match

_log = logging.getLogger(__name__)

# 1.1: top-down by default, in-image points, centred closing; 1.2: fingers put down in free space;
# 1.3: a point with only table under its pixel fails, objects with the true manifold out of view left out;
# 1.4: every trial in a fresh world (trial.py), 95 % intervals by resampling objects (bootstrap);
# 1.5: every object in view tried (an unmatched one fails for the predictions), rates over all
# objects and over the matched ones; the official protocol of the leaderboard (OFFICIAL)
REPORT_VERSION = "1.5"
# The leaderboard's grasp protocol: one entry's run is about 4 minutes on 2 cores (about 400
# objects, 2,400 trials) and its intervals over objects about +-4 points (docs/GRASPING.md).
OFFICIAL = {"scenes": 100, "grasps_per_object": 2, "seed": 0, "approach": "top", "class_agnostic": True}
BOOTSTRAP = 2000  # resamples of the objects for the 95 % intervals
METHODS = ("predictions", "ground_truth", "random")


@dataclass(frozen=True)
class Target:
    """One matched ground-truth object and the k-point manifold of each method."""

    annotation_id: int
    instance_id: int
    category_id: int
    manifold: str
    points: dict[str, list[list[float]] | None]  # method -> [k, 2]; predictions None: unmatched

    @property
    def matched(self) -> bool:
        return self.points.get("predictions") is not None


def wilson(held: int, n: int, z: float = 1.96) -> list[float]:
    """95 % Wilson score interval of a success rate (sensible at 0 and n successes)."""
    if n == 0:
        return [0.0, 1.0]
    p = held / n
    d = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / d
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return [max(0.0, centre - half), min(1.0, centre + half)]


def _rng(*key: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(list(key))))


def targets(gt, records: list[dict], seed: int, class_agnostic: bool,
            image_ids: set[int] | None = None) -> tuple[dict[int, list[Target]], int]:
    """Per image id (all of gt's, or `image_ids`), every object with its true and random
    manifolds and, where a prediction with keypoints matches it, the predicted one; and how many
    objects were left out because their true manifold lies wholly outside the image (no method
    can be asked to grasp what the camera does not show)."""
    matched = {pair.gt["id"]: pair.pred for pair in match(gt, records, class_agnostic)
               if "keypoints" in pair.pred}
    out: dict[int, list[Target]] = {}
    out_of_view = 0
    for a in sorted(gt.coco["annotations"], key=lambda a: (a["image_id"], a["id"])):
        if image_ids is not None and a["image_id"] not in image_ids:
            continue
        manifold = gt.categories[a["category_id"]].get("manifold", "line")
        kg = np.asarray(a["keypoints"], float).reshape(-1, 3)
        k = int((kg[:, 2] > 0).sum())
        image = gt.images[a["image_id"]]
        if not in_view(kg[:k, :2], manifold, image["width"], image["height"]):
            out_of_view += 1
            continue
        rand = points_in_box(_rng(seed, a["image_id"], a["id"], 2), a["bbox"], k)
        pred = matched.get(a["id"])
        mine = None if pred is None else np.asarray(pred["keypoints"], float).reshape(-1, 3)[:k, :2]
        pts = {"predictions": mine, "ground_truth": kg[:k, :2], "random": rand}
        out.setdefault(a["image_id"], []).append(Target(
            a["id"], a["segmentation_id"], a["category_id"], manifold,
            {m: None if p is None else np.round(p, 4).tolist() for m, p in pts.items()}))
    return out, out_of_view


def plan(job: tuple) -> tuple[list[tuple[dict, int | None, GraspPose | None]], float, list]:
    """One image's trials before any is run: per sampled point its record, the target's
    instance id and the grasp pose (None where nothing is tried: no point of the manifold in
    the image, or nothing but the far plane or the table under the pixel). Also the scene's
    table size and objects."""
    subset_dir, image, table_size, objects, tgts, n, seed, approach, methods, grasps = job
    depth_png = np.asarray(read_image(subset_dir, image["depth_file"]), dtype=np.float64)
    depth_m = depth_png * image["depth_scale"] / 1000.0
    far = float(image["far"])
    cam = Camera(np.asarray(image["K"], float), np.asarray(image["world_to_camera"], float))
    opening = DEFAULT.opening
    planned: list[tuple[dict, int | None, GraspPose | None]] = []
    failed = {"held": False, "collided": False, "rise": 0.0, "no_surface": True}
    slots, off = ({}, []) if grasps is None else assign(grasps, tgts, n, subset_dir, image, cam)
    for t in tgts:
        for code, method in enumerate(METHODS):
            if method not in methods:
                continue
            matched = t.matched if grasps is None else bool(slots.get(t.annotation_id))
            base = {"method": method, "image_id": image["id"], "annotation_id": t.annotation_id,
                    "category_id": t.category_id, "matched": matched}
            if method == "predictions" and grasps is not None:  # a planner's grasps of this object
                planned += _planner_trials(slots.get(t.annotation_id, []), base, n, cam, depth_m, far,
                                           approach, t.instance_id)
                continue
            if t.points[method] is None:  # no prediction of this object: nothing is grasped
                planned += [({**base, "uv": None, **failed, "no_surface": False, "unmatched": True},
                             None, None)] * n
                continue
            uvs, dirs = sample_in_image(np.asarray(t.points[method]), t.manifold, n,
                                        _rng(seed, image["id"], t.annotation_id, code + 10),
                                        image["width"], image["height"])
            for _ in range(n - len(uvs)):  # no point of this manifold in the image
                planned.append(({**base, "uv": None, **failed}, None, None))
            z = depth_at(depth_m, uvs)
            top = cam.lift(uvs, z)[:, 2] if len(uvs) else np.zeros(0)
            for uv, d, zi, hi in zip(uvs, dirs, z, top, strict=True):
                rec = {**base, "uv": [round(float(v), 2) for v in uv]}
                # nothing under the pixel (the far plane) or only the table: nothing to grasp
                if zi >= far * 0.999 or hi <= MIN_HEIGHT:
                    planned.append(({**rec, **failed}, None, None))
                    continue
                g = grasp_pose(cam, uv, d, float(zi), approach, gripper=DEFAULT, depth_image=depth_m)
                tips = cam.project(np.stack([g.position - g.closing * opening / 2,
                                             g.position + g.closing * opening / 2]))
                rec["fingers_uv"] = np.round(tips, 2).tolist()
                planned.append((rec, t.instance_id, g))
    for j, g in enumerate(off):  # on no object: it lifts nothing, a failed grasp of its own
        rec = {"method": "predictions", "image_id": image["id"], "annotation_id": -1 - j,
               "category_id": None, "matched": False, "uv": list(g.uv), **failed,
               "no_surface": False, "off_object": True, "grasp": g.index}
        if g.impossible:
            rec["impossible"] = g.impossible
        planned.append((rec, None, None))
    return planned, table_size, objects


def assign(grasps: list, tgts: list[Target], n: int, subset_dir: str, image: dict, cam: Camera):
    """A planner's grasps of one image to the objects they are for: the first n * (objects in
    view) by score (ties in file order) are taken, each given to the object its centre pixel
    shows in the segmentation (a pose: its translation's pixel), or else to the object with a
    pixel nearest that one within half the grasp's opening (the fingers straddle it); an object
    keeps its first n. Returns {annotation id: [grasps]} and the taken grasps on no object."""
    seg = np.asarray(read_image(subset_dir, image["segmentation_file"]))
    by_instance = {t.instance_id: t.annotation_id for t in tgts}
    slots: dict[int, list] = {}
    off = []
    for g in sorted(grasps, key=lambda g: (-g.score, g.index))[:n * len(tgts)]:
        if g.kind == "poses" and g.translation[2] <= 0:  # behind the camera: on no pixel
            off.append(g)
            continue
        u, v = _pixel_of(g, cam)
        ann = _object_at(seg, u, v, _half_opening_px(g, cam, v), by_instance)
        if ann is None:
            off.append(g if g.kind == "rectangles" else _with_uv(g, u, v))
        elif len(slots.setdefault(ann, [])) < n:
            slots[ann].append(g)
    return slots, off


def _half_opening_px(g, cam: Camera, v: float) -> float:
    if g.kind == "rectangles":
        return g.opening_px / 2
    return g.width_m / 2 * float(cam.K[0, 0]) / g.translation[2]


def _object_at(seg: np.ndarray, u: float, v: float, radius: float, by_instance: dict) -> int | None:
    """The annotation of the object at pixel (u, v), or of the one nearest it within `radius` px."""
    h, w = seg.shape[:2]
    r = int(np.ceil(max(radius, 0.0)))
    c0, r0 = int(np.floor(u)), int(np.floor(v))
    if 0 <= c0 < w and 0 <= r0 < h and int(seg[r0, c0]) in by_instance:
        return by_instance[int(seg[r0, c0])]
    rows = slice(max(r0 - r, 0), min(r0 + r + 1, h))
    cols = slice(max(c0 - r, 0), min(c0 + r + 1, w))
    window = seg[rows, cols]
    ys, xs = np.nonzero(np.isin(window, list(by_instance)))
    if not len(ys):
        return None
    d2 = (xs + cols.start + 0.5 - u) ** 2 + (ys + rows.start + 0.5 - v) ** 2
    best = np.lexsort((window[ys, xs], d2))[0]  # nearest; equal distances: the lower id
    if d2[best] > radius ** 2:
        return None
    return by_instance[int(window[ys[best], xs[best]])]


def _pixel_of(g, cam: Camera) -> tuple[float, float]:
    if g.kind == "rectangles":
        return g.uv
    x = cam.K @ np.asarray(g.translation)
    return float(x[0] / x[2]), float(x[1] / x[2])


def _with_uv(g, u: float, v: float):
    from dataclasses import replace

    return replace(g, uv=(round(u, 2), round(v, 2)))


def pose_in_world(g, cam: Camera) -> GraspPose:
    """A 6-DoF grasp (camera frame, GraspNet's columns approach, closing, cross) as ours (world,
    columns closing, jaw, approach). With a depth (graspnetAPI's: the fingertips reach `depth`
    past the translation along the approach) our closing point, which the fingertips pass by
    the gripper's tip_beyond, moves along the approach by depth - tip_beyond; without one the
    translation is the closing point."""
    R, t = cam.world_to_camera[:3, :3], cam.world_to_camera[:3, 3]
    gn = np.asarray(g.rotation)
    ours = R.T @ np.column_stack([gn[:, 1], gn[:, 2], gn[:, 0]])
    point = np.asarray(g.translation, dtype=float)
    if g.depth_m is not None:
        point = point + (g.depth_m - DEFAULT.tip_beyond) * gn[:, 0]
    return GraspPose(R.T @ (point - t), ours)


def _planner_trials(mine: list, base: dict, n: int, cam: Camera, depth_m: np.ndarray, far: float,
                    approach: str, instance_id: int) -> list:
    """One object's n slots of a planner's grasps: each grasp tried, the missing ones failed."""
    failed = {"held": False, "collided": False, "rise": 0.0, "no_surface": False}
    out = []
    for g in mine:
        u, v = _pixel_of(g, cam)
        rec = {**base, "uv": [round(u, 2), round(v, 2)], "grasp": g.index}
        if g.impossible:  # the gripper cannot execute it: it fails as this one grasp
            out.append(({**rec, **failed, "impossible": g.impossible}, None, None))
            continue
        if g.kind == "poses":  # executed as given: the planner chose every degree of freedom
            pose = pose_in_world(g, cam)
        else:  # a rectangle is a pixel and a direction: lifted and put down as a manifold point
            uv = np.array([u, v])
            z = float(depth_at(depth_m, uv[None])[0])
            if z >= far * 0.999 or cam.lift(uv[None], np.array([z]))[0, 2] <= MIN_HEIGHT:
                out.append(({**rec, **failed, "no_surface": True}, None, None))
                continue
            pose = grasp_pose(cam, uv, np.asarray(g.direction), z, approach, gripper=DEFAULT,
                              depth_image=depth_m)
        tips = cam.project(np.stack([pose.position - pose.closing * DEFAULT.opening / 2,
                                     pose.position + pose.closing * DEFAULT.opening / 2]))
        rec["fingers_uv"] = np.round(tips, 2).tolist()
        out.append((rec, instance_id, pose))
    out += [({**base, "uv": None, **failed, "unmatched": True}, None, None)] * (n - len(mine))
    return out


def _image_trials(job: tuple) -> list[dict]:
    """All trials of one image (runs in a worker), each in a fresh world (trial.py)."""
    planned, table_size, objects = plan(job)
    trials = []
    with GraspScene(table_size, objects) as scene:
        for rec, instance_id, g in planned:
            trials.append(rec if g is None else {**rec, **scene.trial(instance_id, g).to_dict()})
    return trials


def object_bootstrap(trials: list[dict], rng: np.random.Generator, resamples: int = BOOTSTRAP) -> list[float]:
    """95 % percentile interval of the success rate, resampling *objects* with replacement.

    An object's grasps are not independent (a mug lying on its side collides 5 times in a row),
    so counting every grasp as a draw (Wilson) makes intervals too narrow; the object is the
    unit that was sampled."""
    per: dict[tuple, list[int]] = {}
    for t in trials:
        c = per.setdefault((t["image_id"], t["annotation_id"]), [0, 0])
        c[0] += bool(t["held"])
        c[1] += 1
    if not per:
        return [0.0, 1.0]
    held, n = (np.array(v, dtype=np.int64) for v in zip(*(per[k] for k in sorted(per)), strict=True))
    idx = rng.integers(0, len(n), size=(resamples, len(n)))
    rates = held[idx].sum(axis=1) / n[idx].sum(axis=1)
    lo, hi = np.percentile(rates, [2.5, 97.5])
    return [float(lo), float(hi)]


def _summary(trials: list[dict], rng: np.random.Generator) -> dict:
    n = len(trials)
    held = sum(t["held"] for t in trials)
    lo, hi = object_bootstrap(trials, rng)
    share = lambda key: round(sum(bool(t.get(key)) for t in trials) / n, 6) if n else None  # noqa: E731
    return {"trials": n, "held": held, "success": round(held / n, 6) if n else None,
            "objects": len({(t["image_id"], t["annotation_id"]) for t in trials}),
            "ci95": [round(lo, 4), round(hi, 4)], "collided": share("collided"),
            "no_surface": share("no_surface"), "unmatched": share("unmatched")}


def summarize(trials: list[dict], categories: dict[int, dict], seed: int = 0) -> dict:
    """Per method: over all objects tried (`overall`, an unmatched object's grasps failed), over
    the objects a prediction matched (`matched`), and per category over all; each interval's
    resamples seeded by (seed, method, category, which objects), so the report depends on the
    seed alone."""
    out = {}
    for code, m in enumerate(METHODS):
        mine = [t for t in trials if t["method"] == m]
        per_cat = {c["name"]: _summary([t for t in mine if t["category_id"] == cid], _rng(seed, 3, code, cid))
                   for cid, c in categories.items() if any(t["category_id"] == cid for t in mine)}
        out[m] = {"overall": _summary(mine, _rng(seed, 3, code, 0)),
                  "matched": _summary([t for t in mine if t["matched"]], _rng(seed, 4, code, 0)),
                  "per_category": per_cat}
    return out


def image_jobs(subset_dir: Path, gt, tg: dict[int, list[Target]], image_ids: list[int], n: int, seed: int,
               approach: str, methods: tuple[str, ...] = METHODS, planned: dict | None = None) -> list[tuple]:
    """One job per image with a target: what plan() and _image_trials() need. `planned`: a
    grasp planner's grasps by image id (planner_grasps.py), in place of manifold predictions."""
    tables, objects = scene_objects(subset_dir, {scene_index(i) for i in tg})  # by scene index
    return [(str(subset_dir), gt.images[i], tables[scene_index(i)], objects.get(scene_index(i), []), tg[i],
             n, seed, approach, tuple(methods), None if planned is None else planned.get(i, []))
            for i in image_ids if i in tg]


def settings(seed: int, grasps_per_object: int, approach: str, class_agnostic: bool) -> dict:
    """The protocol's settings as a report records them (the geometry's constants and the gripper
    with the options): two reports with equal settings and version were made alike."""
    return {"seed": seed, "grasps_per_object": grasps_per_object, "approach": approach,
            "inward_m": INWARD, "table_clearance_m": TABLE_CLEARANCE,
            "free_margin_m": FREE_MARGIN, "max_shift_m": MAX_SHIFT, "min_part_height_m": MIN_HEIGHT,
            "class_agnostic": class_agnostic, "gripper": DEFAULT.to_dict()}


def _inputs(path: Path, gt, chosen: set, seed: int, class_agnostic: bool, log):
    """What is tried: manifold predictions (matched to the objects), or a grasp planner's file
    (planner_grasps.py). Returns (kind, planner grasps by image or None, SHA-256, targets,
    objects out of view)."""
    from graspme_bench.grasp.planner_grasps import is_grasp_file, read_grasps
    from graspme_bench.score.api import load_predictions
    from graspme_bench.score.validate import read_json

    value, digest = read_json(path)
    if not is_grasp_file(value):
        preds = load_predictions(path, gt, parsed=(value, digest))
        for w in preds.warnings:
            log(f"warning: {w}")
        tg, out_of_view = targets(gt, [r for r in preds.records if r["image_id"] in chosen], seed,
                                  class_agnostic, chosen)
        if not sum(t.matched for v in tg.values() for t in v):
            log("warning: no prediction with keypoints matches a ground-truth object (mask or box IoU "
                ">= 0.5): the predictions grasp nothing")
        return "manifolds", None, digest, tg, out_of_view
    fmt, grasps = read_grasps(value, gt.images, gt.subset_dir, DEFAULT.opening, DEFAULT.finger_length)
    grasps = _mark_wide_rectangles([g for g in grasps if g.image_id in chosen], gt)  # their depth
    planned: dict[int, list] = {}
    for g in grasps:
        planned.setdefault(g.image_id, []).append(g)
    tg, out_of_view = targets(gt, [], seed, class_agnostic, chosen)
    return fmt, planned, digest, tg, out_of_view


def _mark_wide_rectangles(grasps: list, gt) -> list:
    """The grasps, a rectangle whose opening in metres at the depth under its centre is wider than
    the gripper's stroke marked impossible (it fails as that one grasp)."""
    from dataclasses import replace

    depths: dict[int, np.ndarray] = {}
    out = []
    for g in grasps:
        out.append(g)
        if g.kind != "rectangles":
            continue
        image = gt.images[g.image_id]
        if g.image_id not in depths:
            png = np.asarray(read_image(gt.subset_dir, image["depth_file"]), dtype=np.float64)
            depths[g.image_id] = png * image["depth_scale"] / 1000.0
        z = float(depth_at(depths[g.image_id], np.array([g.uv]))[0])
        if z >= float(image["far"]) * 0.999:
            continue  # nothing under it: it fails without a trial
        metres = g.opening_px * z / float(image["K"][0][0])
        if metres > DEFAULT.opening + 1e-9:
            out[-1] = replace(g, impossible="wider than the stroke")
    return out


def grasp_eval(preds_path: Path, subset_dir: Path, *, grasps_per_object: int = 5, seed: int = 0,
               approach: str = "top", scenes: int | None = None, class_agnostic: bool = False,
               workers: int = 1, progress: bool = False,
               log: Callable[[str], None] = _log.info, methods: tuple[str, ...] = METHODS) -> dict:
    """The report (a JSON-able dict; no timings, so the same inputs give the same bytes).
    `preds_path`: manifold predictions, or a grasp planner's file (planner_grasps.py)."""
    subset_dir = Path(subset_dir)
    if approach not in APPROACHES:
        raise GraspmeError(f"unknown approach {approach!r}; known: {', '.join(APPROACHES)}")
    for f in MERGED:
        if not (subset_dir / f).is_file():
            raise GraspmeError(f"no {f} in {subset_dir}: give a subset folder made by generate")
    gt = load_ground_truth(subset_dir)
    image_ids = sorted(gt.images)[:scenes] if scenes else sorted(gt.images)
    chosen = set(image_ids)
    kind, planned, digest, tg, out_of_view = _inputs(Path(preds_path), gt, chosen, seed, class_agnostic, log)
    n_matched = sum(t.matched for v in tg.values() for t in v)
    if set(methods) - set(METHODS):
        raise GraspmeError(f"unknown methods {sorted(set(methods) - set(METHODS))}; known: {METHODS}")
    jobs = image_jobs(subset_dir, gt, tg, image_ids, grasps_per_object, seed, approach, methods, planned)
    trials: list[dict] = []
    t0 = time.perf_counter()
    bar = Progress(len(jobs), "grasp-eval", unit="images", enabled=progress)
    if workers > 1 and len(jobs) > 1:
        with worker_pool(workers) as ex:
            for res in results_in_order(ex, _image_trials, jobs):
                trials.extend(res)
                bar.update()
    else:
        for job in jobs:
            trials.extend(_image_trials(job))
            bar.update()
    seconds = time.perf_counter() - t0
    tried = sum(1 for t in trials if not t.get("no_surface"))
    log(f"{len(trials)} grasps ({tried} simulated) on {len(jobs)} images in {seconds:.1f} s: "
        f"{seconds / max(tried, 1) * workers:.3f} s per simulated grasp and worker")
    if out_of_view:
        log(f"{out_of_view} objects left out: their true manifold lies wholly outside the image")
    n_gt = sum(1 for a in gt.coco["annotations"] if a["image_id"] in chosen)
    if planned is not None:
        n_matched = len({(t["image_id"], t["annotation_id"]) for t in trials
                         if t["method"] == "predictions" and t["matched"]})
        off = sum(1 for t in trials if t.get("off_object"))
        log(f"{n_matched} objects with a planned grasp on them; {off} of the grasps tried lie on no object")
    return {
        "grasp_eval_version": REPORT_VERSION,
        "predictions": _what_was_tried(preds_path, digest, kind, trials),
        "ground_truth": {"split": gt.split, "subset": gt.subset, "annotations_sha256": gt.digest,
                         "images": len(image_ids), "objects": n_gt, "tried": sum(len(v) for v in tg.values()),
                         "matched": n_matched, "out_of_view": out_of_view},
        "settings": settings(seed, grasps_per_object, approach, class_agnostic),
        "methods": {m: v for m, v in summarize(trials, gt.categories, seed).items() if m in methods},
        "trials": trials,
    }


def _what_was_tried(preds_path, digest: str, fmt: str, trials: list) -> dict:
    """The report's "predictions": the file, its kind (manifolds, rectangles or poses), its format
    where that is another (cornell, graspnet), and the planner's grasps the gripper could not
    execute, by reason (each failed as that one grasp)."""
    from graspme_bench.grasp.planner_grasps import KIND_OF

    out = {"file": Path(preds_path).name, "sha256": digest, "kind": KIND_OF.get(fmt, fmt)}
    if out["kind"] != fmt:
        out["format"] = fmt
    impossible: dict[str, int] = {}
    for t in trials:
        if t.get("impossible"):
            impossible[t["impossible"]] = impossible.get(t["impossible"], 0) + 1
    if impossible:
        out["impossible"] = dict(sorted(impossible.items()))
    return out


def write_report(report: dict, path: Path) -> None:
    from graspme_bench.io import write_bytes_atomic

    write_bytes_atomic(Path(path), (json.dumps(report, indent=1) + "\n").encode())


def read_report(path: Path) -> dict:
    try:
        report = json.loads(Path(path).read_bytes())
    except (OSError, ValueError) as e:
        raise GraspmeError(f"cannot read grasp report {path}: {e}") from None
    if not isinstance(report, dict) or "grasp_eval_version" not in report or \
            not isinstance(report.get("trials"), list):
        raise GraspmeError(f"{path} is not a grasp-eval report")
    return report


def table(report: dict) -> str:
    """A plain-text summary per method: over all objects tried ("all"), over the matched ones
    ("matched"), and per category: success (95 % interval over objects), and the grasps that collided on the
    approach, had no surface under their pixel, or had no prediction to come from."""
    lines = [f"{'':<16} {'method':<13} {'objects':>7} {'grasps':>7} {'held %':>7} {'95 % interval':>15} "
             f"{'collided %':>11} {'no surface %':>13} {'unmatched %':>12}"]
    for m, res in report["methods"].items():
        rows = [("all", res["overall"]), ("matched", res.get("matched")),
                *res["per_category"].items()]
        for name, s in rows:
            if not s or not s["trials"]:
                continue
            lo, hi = s["ci95"]
            held = 100 * s["held"] / s["trials"]
            lines.append(f"{name:<16} {m:<13} {s['objects']:>7} {s['trials']:>7} {held:>7.1f} "
                         f"{f'{100 * lo:.1f}-{100 * hi:.1f}':>15} {100 * s['collided']:>11.1f} "
                         f"{100 * s['no_surface']:>13.1f} {100 * (s.get('unmatched') or 0):>12.1f}")
    return "\n".join(lines)
