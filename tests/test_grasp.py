"""grasp-eval: the geometry of a grasp, the gripper on known objects, and the evaluation."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from graspme_bench.dataset.layout import image_id, scene_index
from graspme_bench.grasp.evaluate import grasp_eval, wilson
from graspme_bench.grasp.geometry import Camera, GraspPose, frame, grasp_pose, sample_line, sample_surface
from graspme_bench.grasp.trial import GraspScene, SceneObject
from graspme_bench.objects.catalog import default_catalog
from graspme_bench.objects.instance import build_instance
from graspme_bench.sim.camera import hemisphere_camera
from graspme_bench.sim.physics import Pose

FIRST = image_id("test", 0)  # the fixtures' first scene (a test subset)

DOWN = np.array([0.0, 0.0, -1.0])


def _lying_cylinder(length, diameter):
    inst = build_instance(default_catalog()["cylinder"], {"length": length, "diameter": diameter})
    s = np.sqrt(0.5)  # 90 degrees about x: the cylinder's axis (its z) along the world's y
    return SceneObject(1, inst, Pose((0.0, 0.0, diameter / 2), (s, 0.0, 0.0, s)))


def test_a_lying_cylinder_grasped_across_its_axis_from_above_holds():
    obj = _lying_cylinder(0.2, 0.05)
    with GraspScene(0.8, [obj]) as scene:
        out = scene.trial(1, GraspPose(np.array([0.0, 0.0, 0.025]), frame(DOWN, np.array([1.0, 0, 0]))))
    assert out.held and not out.collided and out.rise > 0.09


def test_the_same_grasp_turned_90_degrees_fails_on_a_cylinder_longer_than_the_opening():
    obj = _lying_cylinder(0.2, 0.05)  # 20 cm between the caps; the gripper opens 8.5 cm
    with GraspScene(0.8, [obj]) as scene:
        out = scene.trial(1, GraspPose(np.array([0.0, 0.0, 0.025]), frame(DOWN, np.array([0, 1.0, 0]))))
    assert not out.held and out.collided


def test_a_grasp_beside_the_object_does_not_lift_it():
    obj = _lying_cylinder(0.2, 0.05)
    with GraspScene(0.8, [obj]) as scene:
        # 6 cm beside the axis: the fingers close on air (the near one clear of the body)
        out = scene.trial(1, GraspPose(np.array([0.1, 0.0, 0.03]), frame(DOWN, np.array([1.0, 0, 0]))))
    assert not out.held and out.rise < 0.01


def test_trials_do_not_depend_on_the_ones_before():
    obj = _lying_cylinder(0.16, 0.04)
    good = GraspPose(np.array([0.0, 0.03, 0.02]), frame(DOWN, np.array([1.0, 0.1, 0])))
    bad = GraspPose(np.array([0.0, 0.0, 0.02]), frame(DOWN, np.array([0, 1.0, 0])))
    with GraspScene(0.8, [obj]) as scene:
        first = scene.trial(1, good)
        scene.trial(1, bad)
        again = scene.trial(1, good)
    assert first == again


def test_sample_line_is_uniform_by_length_and_on_the_polyline():
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 30.0]])  # lengths 10 and 30
    uv, d = sample_line(pts, 4000, np.random.default_rng(0))
    first = uv[:, 1] < 1e-9
    assert abs(first.mean() - 0.25) < 0.03
    assert np.allclose(d[first], [1, 0]) and np.allclose(d[~first], [0, 1])
    assert np.all((uv[first, 0] >= 0) & (uv[first, 0] <= 10)) and np.allclose(uv[~first, 0], 10)


def test_sample_surface_stays_inside_the_polygon():
    tri = np.array([[0.0, 0.0], [40.0, 0.0], [0.0, 10.0]])
    uv, d = sample_surface(tri, 500, np.random.default_rng(1))
    assert np.all(uv[:, 0] >= 0) and np.all(uv[:, 1] >= 0)
    assert np.all(uv[:, 0] / 40 + uv[:, 1] / 10 <= 1 + 1e-9)
    assert abs(abs(d[0, 0]) - 1) < 0.05  # the principal axis is about x


def _camera(size=256):
    cam = hemisphere_camera(30.0, 60.0, 0.7, (0.0, 0.0, 0.0), 42.0, size, 0.05, 3.0)
    return Camera(cam.intrinsics(), cam.world_to_camera())


def test_lift_inverts_the_projection():
    cam = _camera()
    X = np.array([[0.05, -0.02, 0.03], [-0.1, 0.08, 0.0]])
    uv = cam.project(X)
    z = (X @ cam.world_to_camera[:3, :3].T + cam.world_to_camera[:3, 3])[:, 2]
    assert np.allclose(cam.lift(uv, z), X, atol=1e-9)


@pytest.mark.parametrize("approach", ["camera", "top"])
def test_the_fingers_close_across_the_manifold(approach):
    cam = _camera()
    uv, d = np.array([120.0, 140.0]), np.array([0.8, 0.6])
    X = cam.lift(uv[None], np.array([0.6]))[0]
    g = grasp_pose(cam, uv, d, 0.6, approach)
    assert abs(np.linalg.det(g.rotation) - 1) < 1e-9 and abs(g.closing @ g.approach) < 1e-9
    # the point lies 1 cm past the surface along the view ray
    assert abs(np.linalg.norm(g.position - X) - 0.01) < 1e-9
    if approach == "camera":
        assert np.allclose(g.approach, (X - cam.eye) / np.linalg.norm(X - cam.eye))
        # the closing line's image is perpendicular to the manifold's image direction
        a, b = cam.project(np.stack([g.position - 0.01 * g.closing, g.position + 0.01 * g.closing]))
        c = (b - a) / np.linalg.norm(b - a)
        assert abs(c @ d) < 1e-3
    else:
        assert np.allclose(g.approach, DOWN) and abs(g.closing[2]) < 1e-12


def _planned(subset_dir, preds_path, scenes, n):
    from graspme_bench.grasp.evaluate import image_jobs, plan, targets
    from graspme_bench.score.api import load_predictions
    from graspme_bench.score.groundtruth import load_ground_truth

    gt = load_ground_truth(subset_dir)
    ids = sorted(gt.images)[:scenes]
    records = [r for r in load_predictions(preds_path, gt).records if r["image_id"] in ids]
    tg, _ = targets(gt, records, 0, False)
    return [plan(job) for job in image_jobs(subset_dir, gt, tg, ids, n, 0, "top")]


def _oracle(subset_dir, path):
    from graspme_bench.baselines.oracle import plugin

    path.write_text(json.dumps(plugin.predict(subset_dir, {})))
    return path


def test_a_scenes_trials_are_the_same_run_forwards_backwards_or_alone(complex_ds, tmp_path):
    """In a cluttered scene, every trial's outcome (to the last bit of its rise) is the same
    whichever trials ran before it in the process: forwards, backwards, or alone in a new scene.
    (With pybullet's restoreState instead of a fresh world, 16 of this scene's 44 trials
    differed run backwards, one of them held in one order and not in the other.)"""
    planned, table_size, objects = _planned(complex_ds, _oracle(complex_ds, tmp_path / "o.json"), 2, 2)[1]
    tried = [(k, g) for _, k, g in planned if g is not None]
    assert len(objects) >= 4 and len(tried) >= 12
    with GraspScene(table_size, objects) as scene:
        forwards = [scene.trial(k, g) for k, g in tried]
        backwards = [scene.trial(k, g) for k, g in reversed(tried)][::-1]
    assert forwards == backwards
    for i in (0, len(tried) // 2, len(tried) - 1):
        with GraspScene(table_size, objects) as alone:
            assert alone.trial(*tried[i]) == forwards[i]
    assert any(o.held for o in forwards) and not all(o.held for o in forwards)


def test_ground_truth_trials_do_not_depend_on_the_file_evaluated(complex_ds, tmp_path):
    """The ceiling (ground-truth trials) of a random baseline's run equals the oracle's, field by
    field, in cluttered scenes: the other methods' trials run between them change nothing."""
    from graspme_bench.baselines.random_keypoints import plugin

    path = tmp_path / "random.json"
    path.write_text(json.dumps(plugin.predict(complex_ds, {"seed": 3, "boxes": None})))
    runs = [grasp_eval(p, complex_ds, grasps_per_object=2, seed=0, approach="top", log=lambda m: None)
            for p in (_oracle(complex_ds, tmp_path / "o.json"), path)]
    mine, theirs = ([t for t in r["trials"] if t["method"] == "ground_truth"] for r in runs)
    assert len(mine) >= 12 and theirs == mine
    assert runs[0]["methods"]["ground_truth"] == runs[1]["methods"]["ground_truth"]


def test_wilson_interval():
    assert wilson(0, 0) == [0.0, 1.0]
    lo, hi = wilson(0, 10)
    assert lo == 0.0 and abs(hi - 0.2775) < 1e-3
    lo, hi = wilson(50, 100)
    assert abs(lo - 0.4038) < 1e-3 and abs(hi - 0.5962) < 1e-3


@pytest.fixture(scope="module")
def oracle_preds(simple_ds, tmp_path_factory):
    from graspme_bench.baselines.oracle import plugin

    path = tmp_path_factory.mktemp("grasp") / "oracle.json"
    path.write_text(json.dumps(plugin.predict(simple_ds, {})))
    return path


@pytest.fixture(scope="module")
def report(simple_ds, oracle_preds):
    return grasp_eval(oracle_preds, simple_ds, grasps_per_object=3, seed=0, approach="top",
                      log=lambda m: None)


def test_the_printed_table_is_the_report_recounted_from_its_trials(report, simple_ds):
    """Every row of the printed table (all objects, the matched ones, each category; method): its
    objects, grasps, held %, collided %, no-surface % and unmatched %, recounted from the report's
    per-trial records (not from its summaries); the interval holds the rate."""
    from graspme_bench.grasp.evaluate import table

    coco = json.loads((simple_ds / "annotations.json").read_text())
    names = {c["id"]: c["name"] for c in coco["categories"]}
    groups: dict = {}
    for t in report["trials"]:
        for key in ("all", names[t["category_id"]], *(("matched",) if t["matched"] else ())):
            groups.setdefault((key, t["method"]), []).append(t)
    rows = [line.split() for line in table(report).splitlines()[1:]]
    assert sorted((r[0], r[1]) for r in rows) == sorted(groups)
    for name, method, objects, n, held, interval, collided, no_surface, unmatched in rows:
        trials = groups[(name, method)]
        assert int(n) == len(trials)
        assert int(objects) == len({(t["image_id"], t["annotation_id"]) for t in trials})
        rate = 100 * sum(t["held"] for t in trials) / len(trials)
        lo, hi = (float(v) for v in interval.split("-"))
        assert lo - 0.05 <= rate <= hi + 0.05
        for shown, key in ((held, "held"), (collided, "collided"), (no_surface, "no_surface"),
                           (unmatched, "unmatched")):
            want = 100 * sum(bool(t.get(key)) for t in trials) / len(trials)
            assert abs(float(shown) - want) <= 0.051, (name, method, key)


def _clustered(held_objects: int, failed_objects: int, grasps: int) -> list[dict]:
    return [{"image_id": 0, "annotation_id": o, "held": o < held_objects}
            for o in range(held_objects + failed_objects) for _ in range(grasps)]


def test_intervals_resample_objects_not_grasps():
    """20 objects that hold all 5 grasps or none: the rate is a binomial over 20 objects
    (95 % half-width 1.96 sqrt(0.25 / 20) = 0.219), not over 100 independent grasps (0.098)."""
    from graspme_bench.grasp.evaluate import _rng, object_bootstrap

    lo, hi = object_bootstrap(_clustered(10, 10, 5), _rng(0))
    assert abs((hi - lo) / 2 - 0.219) < 0.03, (lo, hi)
    w_lo, w_hi = wilson(50, 100)
    assert hi - lo > 1.8 * (w_hi - w_lo)
    # the same objects with one grasp each: the same interval (the object is the unit)
    assert object_bootstrap(_clustered(10, 10, 1), _rng(0)) == [lo, hi]
    assert object_bootstrap(_clustered(4, 0, 5), _rng(0)) == [1.0, 1.0]
    assert object_bootstrap([], _rng(0)) == [0.0, 1.0]
    assert object_bootstrap(_clustered(10, 10, 5), _rng(1)) != [lo, hi]  # seeded, not fixed


def test_ground_truth_manifolds_hold_far_more_often_than_random_points(report):
    m = report["methods"]
    gt, rnd = m["ground_truth"]["overall"], m["random"]["overall"]
    assert gt["trials"] == rnd["trials"] >= 60
    assert gt["success"] >= 0.5 and gt["success"] - rnd["success"] >= 0.3, (gt, rnd)
    assert gt["ci95"][0] > rnd["ci95"][1]  # the intervals do not overlap
    g = report["ground_truth"]  # the oracle matches every object; none here is out of view
    assert g["matched"] + g["out_of_view"] == g["objects"] and g["out_of_view"] == 0


def test_the_same_seed_gives_the_same_report_whatever_the_workers(report, simple_ds, oracle_preds):
    again = grasp_eval(oracle_preds, simple_ds, grasps_per_object=3, seed=0, approach="top",
                       workers=2, log=lambda m: None)
    assert json.dumps(again) == json.dumps(report)
    other = grasp_eval(oracle_preds, simple_ds, grasps_per_object=3, seed=1, approach="top",
                       scenes=3, log=lambda m: None)
    mine = [t["uv"] for t in report["trials"] if scene_index(t["image_id"]) < 3]
    assert [t["uv"] for t in other["trials"]] != mine


def test_cli_grasp_eval_and_show(simple_ds, oracle_preds, tmp_path):
    from PIL import Image

    from graspme_bench.cli import cli

    out = tmp_path / "g.json"
    r = CliRunner().invoke(cli, ["grasp-eval", str(oracle_preds), "--data", str(simple_ds), "--scenes", "2",
                                 "--grasps-per-object", "1", "--json", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    assert "ground_truth" in r.output and json.loads(out.read_text())["ground_truth"]["images"] == 2
    png = tmp_path / "g.png"
    r = CliRunner().invoke(cli, ["show", str(simple_ds), "--grasps", str(out), "-o", str(png)])
    assert r.exit_code == 0, r.output
    assert Image.open(png).size[0] > 128
    bad = tmp_path / "bad.json"
    bad.write_text("[{\"image_id\": 0}]")
    r = CliRunner().invoke(cli, ["grasp-eval", str(bad), "--data", str(simple_ds)])
    assert r.exit_code != 0 and "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1


def test_poses_are_backed_off_until_the_open_gripper_clears_the_table():
    from graspme_bench.grasp.geometry import TABLE_CLEARANCE, clear_of_table
    from graspme_bench.grasp.gripper import DEFAULT

    corners = DEFAULT.corners()
    tilted = frame(np.array([0.3, 0.0, -1.0]), np.array([0.0, 0.0, 1.0]))  # one finger lower
    low = GraspPose(np.array([0.0, 0.0, 0.01]), tilted)
    fixed = clear_of_table(low, corners)
    world = corners @ fixed.rotation.T + fixed.position
    assert abs(world[:, 2].min() - TABLE_CLEARANCE) < 1e-9
    assert np.array_equal(fixed.rotation, low.rotation)
    moved = fixed.position - low.position
    assert np.allclose(np.cross(moved, low.approach), 0, atol=1e-12) and moved @ low.approach < 0
    high = GraspPose(np.array([0.0, 0.0, 0.2]), tilted)
    assert clear_of_table(high, corners) is high


def test_predictions_that_match_nothing_grasp_nothing_and_the_ceiling_stays(simple_ds, tmp_path):
    """Protocol 1.5, the robot's view: every object in view is tried; where no prediction matches
    it, each of its grasps fails without a simulation (`unmatched`), and the truth's and random's
    grasps of it are tried as for any object."""
    preds = tmp_path / "far.json"
    preds.write_text(json.dumps([{"image_id": FIRST, "category_id": 1, "score": 0.9, "bbox": [0, 0, 3, 3],
                                  "keypoints": [1, 1, 1, 2, 2, 1]}]))
    said = []
    r = grasp_eval(preds, simple_ds, grasps_per_object=1, scenes=3, log=said.append)
    g = r["ground_truth"]
    assert g["matched"] == 0 and g["tried"] + g["out_of_view"] == g["objects"] > 0
    mine = [t for t in r["trials"] if t["method"] == "predictions"]
    assert len(mine) == g["tried"] and all(t["unmatched"] and not t["held"] and "fingers_uv" not in t
                                           for t in mine)
    pred = r["methods"]["predictions"]
    assert pred["overall"]["success"] == 0 and pred["overall"]["unmatched"] == 1
    assert pred["matched"]["trials"] == 0
    truth = r["methods"]["ground_truth"]["overall"]
    assert truth["trials"] == g["tried"] and truth["held"] > 0 and truth["unmatched"] == 0
    assert any("the predictions grasp nothing" in m for m in said)


def test_a_detector_that_misses_objects_is_rated_over_all_of_them(simple_ds, oracle_preds, report, tmp_path):
    """The oracle with every second object left out: its rate over the matched objects is the
    oracle's on those objects, its rate over all objects counts each missed one as failed grasps
    (so a detector that finds only easy objects cannot look better than one that finds all), and
    the truth's and random's trials of every object are the oracle run's, matched or not."""
    full = json.loads(oracle_preds.read_text())
    kept = [p for j, p in enumerate(full) if j % 2 == 0]
    half = tmp_path / "half.json"
    half.write_text(json.dumps(kept))
    r = grasp_eval(half, simple_ds, grasps_per_object=3, seed=0, approach="top", log=lambda m: None)
    def by_object(trials):
        out: dict = {}
        for t in trials:  # in the report's order: an object's grasps as they were sampled
            out.setdefault((t["method"], t["image_id"], t["annotation_id"]), []).append(
                {k: v for k, v in t.items() if k != "matched"})
        return out

    before, after = by_object(report["trials"]), by_object(r["trials"])
    missed = {(t["image_id"], t["annotation_id"]) for t in r["trials"] if not t["matched"]}
    assert missed and r["ground_truth"]["matched"] == r["ground_truth"]["tried"] - len(missed)
    assert set(after) == set(before)
    for (method, *obj), trials in after.items():
        if method != "predictions" or tuple(obj) not in missed:
            assert trials == before[(method, *obj)]  # the same trials as in the full oracle's run
        else:
            assert all(t["unmatched"] and not t["held"] for t in trials)
    pred, truth = r["methods"]["predictions"], r["methods"]["ground_truth"]
    assert pred["overall"]["held"] == pred["matched"]["held"]
    assert pred["overall"]["trials"] == truth["overall"]["trials"] == 3 * r["ground_truth"]["tried"]
    assert pred["overall"]["success"] < pred["matched"]["success"]
    on_matched = [t for t in report["trials"] if t["method"] == "predictions"
                  and (t["image_id"], t["annotation_id"]) not in missed]
    assert pred["matched"]["held"] == sum(t["held"] for t in on_matched)


def test_the_closing_point_is_centred_on_the_part_under_it():
    """A lying cylinder (axis along y, 5 cm across) seen from above and aside: a closing point
    1.5 cm off its axis, closing across it, moves to the axis (from the depth image alone); one
    beside it, over bare table, stays where it is."""
    from graspme_bench.grasp.geometry import centre_on_part
    from graspme_bench.sim.physics import Simulator
    from graspme_bench.sim.render import render

    obj = _lying_cylinder(0.2, 0.05)
    view = hemisphere_camera(20.0, 60.0, 0.6, (0.0, 0.0, 0.0), 42.0, 256, 0.05, 3.0)
    with Simulator() as sim:
        sim.add_table(0.8, 0.8, 0.05, (0.5, 0.5, 0.5, 1.0))
        sim.add_object(obj.instance, obj.pose, (0.8, 0.2, 0.2, 1.0))
        depth = render(sim, view).depth
    cam = Camera(view.intrinsics(), view.world_to_camera())
    across = frame(DOWN, np.array([1.0, 0.0, 0.0]))
    off = centre_on_part(cam, depth, GraspPose(np.array([0.015, 0.02, 0.04]), across), 0.085)
    # within 5 mm of the axis (about two pixels at this size), from 15 mm
    assert abs(off.position[0]) < 0.005 and np.allclose(off.position[1:], [0.02, 0.04])
    beside = GraspPose(np.array([0.12, 0.0, 0.02]), across)
    assert np.array_equal(centre_on_part(cam, depth, beside, 0.085).position, beside.position)


def test_fingers_come_down_in_the_free_space_beside_a_neighbour():
    """A box lies where the right finger of a grasp centred on a lying cylinder would come
    down: that grasp collides in the simulation. From the depth image alone, free_fingers moves
    the grasp along the closing line, away from the box, by about the overlap, and the moved
    grasp comes down clear and holds; with the box away the pose is left as it is."""
    from graspme_bench.grasp.geometry import centre_on_part, free_fingers
    from graspme_bench.grasp.gripper import DEFAULT
    from graspme_bench.sim.physics import Simulator
    from graspme_bench.sim.render import render

    cyl = _lying_cylinder(0.2, 0.05)
    box = build_instance(default_catalog()["cuboid"], {"length": 0.1, "width": 0.04, "height": 0.04})
    near = 0.047  # the box's face towards the cylinder; the right finger spans x 42.5-52.5 mm
    # 4 cm high (under the palm), its length along y
    beside = SceneObject(2, box, Pose((near + 0.02, 0.0, 0.02), (0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5))))
    view = hemisphere_camera(0.0, 80.0, 0.6, (0.0, 0.0, 0.0), 42.0, 256, 0.05, 3.0)
    cam = Camera(view.intrinsics(), view.world_to_camera())
    across = frame(DOWN, np.array([1.0, 0.0, 0.0]))

    def depth_of(objects):
        with Simulator() as sim:
            sim.add_table(0.8, 0.8, 0.05, (0.5, 0.5, 0.5, 1.0))
            for o in objects:
                sim.add_object(o.instance, o.pose, (0.8, 0.2, 0.2, 1.0))
            return render(sim, view).depth

    crowded = depth_of([cyl, beside])
    centred = centre_on_part(cam, crowded, GraspPose(np.array([0.0, 0.0, 0.02]), across), 0.085)
    moved = free_fingers(cam, crowded, centred, DEFAULT)
    shift = moved.position - centred.position
    overlap = centred.position[0] + 0.0425 + 0.01 - near
    assert np.allclose(shift[1:], 0) and -overlap - 0.012 < shift[0] < -overlap
    with GraspScene(0.8, [cyl, beside]) as scene:
        assert scene.trial(1, centred).collided
        out = scene.trial(1, moved)
    assert not out.collided and out.held
    alone = free_fingers(cam, depth_of([cyl]), centred, DEFAULT)
    assert alone is centred
    # stood on end (10 cm high), the box is under the palm wherever the fingers could go: kept
    tall = SceneObject(2, box, Pose((near + 0.02, 0.0, 0.05), (0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5))))
    assert free_fingers(cam, depth_of([cyl, tall]), centred, DEFAULT) is centred


def test_only_points_in_the_image_are_sampled():
    from graspme_bench.grasp.geometry import sample_in_image

    rng = np.random.default_rng(0)
    line = np.array([[-50.0, 10.0], [50.0, 10.0]])  # half of it left of the image
    uv, d = sample_in_image(line, "line", 200, rng, 64, 64)
    assert len(uv) == 200 and (uv[:, 0] >= 0).all() and (uv[:, 0] < 64).all()
    assert np.allclose(d, [1, 0])
    uv, _ = sample_in_image(line - [200, 0], "line", 5, rng, 64, 64)
    assert len(uv) == 0  # wholly outside: nothing to try


def test_in_view_is_whether_any_part_of_the_manifold_is_in_the_image():
    from graspme_bench.grasp.geometry import in_view

    assert in_view([[10.0, 10.0], [20.0, 30.0]], "line", 64, 64)
    assert in_view([[-10.0, 32.0], [80.0, 32.0]], "line", 64, 64)  # both ends out, crosses it
    assert not in_view([[-10.0, -5.0], [80.0, -1.0]], "line", 64, 64)  # passes above it
    assert not in_view([[70.0, 10.0], [90.0, 50.0], [100.0, 5.0]], "line", 64, 64)
    around = [[-10.0, -10.0], [100.0, -10.0], [100.0, 100.0], [-10.0, 100.0]]
    assert in_view(around, "surface", 64, 64)  # the image lies inside the polygon
    assert not in_view(around[:3], "line", 64, 64)  # open: two sides that pass by it
    assert not in_view([[-10.0, -10.0], [100.0, -10.0], [100.0, -50.0]], "surface", 64, 64)


def test_a_point_with_only_table_under_it_is_a_failed_grasp(simple_ds, tmp_path):
    """A manifold put on the table beside an object (all its keypoints on one pixel that the
    segmentation shows as table, not background) gives failed grasps that are not simulated,
    while the same object's true manifold is tried in the simulation."""
    from PIL import Image

    from graspme_bench.baselines.oracle import plugin

    preds = [p for p in plugin.predict(simple_ds, {}) if p["image_id"] == FIRST]
    ann = json.loads((simple_ds / "annotations.json").read_text())
    image = next(i for i in ann["images"] if i["id"] == FIRST)
    seg = np.asarray(Image.open(simple_ds / image["segmentation_file"]))
    depth_png = np.asarray(Image.open(simple_ds / image["depth_file"]), dtype=np.float64)
    depth = depth_png * image["depth_scale"] / 1000
    table = (seg == 0) & (depth < image["far"] * 0.999)
    p = preds[0]
    x, y, w, h = p["bbox"]
    rows, cols = np.nonzero(table)
    near = np.abs(cols + 0.5 - (x + w + 6)) + np.abs(rows + 0.5 - (y + h / 2))  # just right of the box
    r, c = rows[np.argmin(near)], cols[np.argmin(near)]
    k = len(p["keypoints"]) // 3
    p["keypoints"] = [float(c) + 0.5, float(r) + 0.5, 2.0] * k
    path = tmp_path / "beside.json"
    path.write_text(json.dumps(preds))
    rep = grasp_eval(path, simple_ds, grasps_per_object=3, scenes=1, log=lambda m: None)
    target = next(a["id"] for a in ann["annotations"] if a["image_id"] == FIRST and a["bbox"] == p["bbox"])
    mine = [t for t in rep["trials"] if t["annotation_id"] == target]
    beside = [t for t in mine if t["method"] == "predictions"]
    truth = [t for t in mine if t["method"] == "ground_truth"]
    assert len(beside) == 3 and all(t["no_surface"] and not t["held"] for t in beside)
    assert len(truth) == 3 and not any(t.get("no_surface") for t in truth)


def test_objects_whose_true_manifold_is_out_of_view_are_left_out(simple_ds, tmp_path):
    """An object whose true keypoints all lie off the image is not graded for any method; the
    report counts it."""
    from graspme_bench.baselines.oracle import plugin
    from graspme_bench.grasp.evaluate import targets
    from graspme_bench.score.api import load_predictions
    from graspme_bench.score.groundtruth import load_ground_truth

    gt = load_ground_truth(simple_ds)
    path = tmp_path / "oracle.json"
    path.write_text(json.dumps([p for p in plugin.predict(simple_ds, {}) if p["image_id"] == FIRST]))
    preds = load_predictions(path, gt).records
    before, out = targets(gt, preds, 0, False)
    assert out == 0
    a = next(a for a in gt.coco["annotations"] if a["image_id"] == FIRST)
    kp = np.asarray(a["keypoints"], float).reshape(-1, 3)
    saved = a["keypoints"]
    try:
        a["keypoints"] = np.column_stack([kp[:, 0] - 10_000, kp[:, 1], kp[:, 2]]).reshape(-1).tolist()
        after, out = targets(gt, preds, 0, False)
    finally:
        a["keypoints"] = saved
    assert out == 1 and sum(map(len, after.values())) == sum(map(len, before.values())) - 1
    assert a["id"] not in {t.annotation_id for v in after.values() for t in v}


def _segment_distance(p, a, b):
    ab, ap = b - a, p - a
    t = np.clip((ap @ ab) / max(ab @ ab, 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


def _inside_polygon(p, poly):
    """Even-odd rule (a point on an edge counts as inside)."""
    x, y = p
    inside = False
    for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        if min(_segment_distance(p, np.array([x0, y0]), np.array([x1, y1])), 1.0) < 0.02:
            return True
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


@pytest.mark.parametrize("scenes", [1, 4, 7])
def test_grasp_eval_counts_and_points_on_part_with_padding(part_ds, tmp_path, scenes):
    """Part pads every type to K = 10 keypoints (v = 0). On its first N scenes: the report's
    images and objects are those scenes' (counted from annotations.json), every matched object
    is graded or counted out of view, each method tries N grasps an object, the truth's points
    lie on the manifold of the real keypoints only (not of the padding, at the object's origin),
    and the random points inside the object's box."""
    from graspme_bench.baselines.oracle import plugin
    from graspme_bench.dataset.layout import scene_index

    preds = tmp_path / "oracle.json"
    preds.write_text(json.dumps(plugin.predict(part_ds, {})))
    rep = grasp_eval(preds, part_ds, grasps_per_object=2 if scenes < 7 else 1, seed=0, scenes=scenes,
                     workers=1, log=lambda m: None)
    per = 2 if scenes < 7 else 1
    coco = json.loads((part_ds / "annotations.json").read_text())
    chosen = [a for a in coco["annotations"] if scene_index(a["image_id"]) < scenes]
    cats = {c["id"]: c for c in coco["categories"]}
    g = rep["ground_truth"]
    assert g["images"] == scenes and g["objects"] == len(chosen)
    assert g["matched"] + g["out_of_view"] == len(chosen)  # the oracle matches every object
    by_ann = {a["id"]: a for a in chosen}
    for method in ("predictions", "ground_truth", "random"):
        mine = [t for t in rep["trials"] if t["method"] == method]
        assert len(mine) == per * g["matched"] and {t["annotation_id"] for t in mine} <= set(by_ann)
        assert rep["methods"][method]["overall"]["trials"] == len(mine)
    padded = 0
    for t in rep["trials"]:
        if t["uv"] is None:
            continue
        a = by_ann[t["annotation_id"]]
        kp = np.asarray(a["keypoints"], float).reshape(-1, 3)
        real = kp[kp[:, 2] > 0, :2]
        padded += len(kp) > len(real)
        p = np.asarray(t["uv"])
        if t["method"] == "random":
            x, y, w, h = a["bbox"]
            assert x - 0.01 <= p[0] <= x + w + 0.01 and y - 0.01 <= p[1] <= y + h + 0.01
        elif t["method"] == "ground_truth":
            if cats[a["category_id"]]["manifold"] == "line":
                d = min(_segment_distance(p, real[i], real[i + 1]) for i in range(len(real) - 1))
                assert d < 0.02, (t, real.tolist())
            else:
                assert _inside_polygon(p, real), (t, real.tolist())
    if scenes > 1:
        assert padded > 0  # the case this test is for occurs


def test_the_palm_is_raised_above_an_upright_mugs_rim():
    """An upright mug seen from above: the manifold's middle shows the inside floor, so the
    grasp point lies low in the cup and the palm (4 cm above the closing point) would come down
    on the rim: that grasp collides. From the depth image alone, raise_palm lifts the grasp by
    the rim's height above the palm's underside plus the margin; the raised grasp closes on the
    body's outside and holds. With nothing under the palm it leaves the pose as it is."""
    from graspme_bench.grasp.geometry import (
        FREE_MARGIN,
        clear_of_table,
        depth_at,
        free_fingers,
        grasp_pose,
        raise_palm,
    )
    from graspme_bench.grasp.gripper import DEFAULT
    from graspme_bench.sim.physics import Simulator
    from graspme_bench.sim.render import render

    params = {"R": 0.027, "H": 0.07, "wall": 0.005, "bottom": 0.008, "hf": 0.33, "tube": 0.005}
    upright = Pose((0.0, 0.0, 0.035), (0.0, 0.0, 0.0, 1.0))
    mug = SceneObject(1, build_instance(default_catalog()["mug"], params), upright)
    view = hemisphere_camera(0.0, 89.0, 0.6, (0.0, 0.0, 0.0), 42.0, 256, 0.05, 3.0)
    cam = Camera(view.intrinsics(), view.world_to_camera())
    with Simulator() as sim:
        sim.add_table(0.8, 0.8, 0.05, (0.5, 0.5, 0.5, 1.0))
        sim.add_object(mug.instance, mug.pose, (0.8, 0.2, 0.2, 1.0))
        depth = render(sim, view).depth
    centre = cam.project(np.array([[0.0, 0.0, 0.0]]))[0]
    z = float(depth_at(depth, centre[None])[0])
    assert cam.lift(centre[None], np.array([z]))[0][2] < 0.02  # the inside floor, not the rim
    # the manifold runs along the handle (the image's v is the world's x here); the fingers
    # close across it, along y
    along = np.array([0.0, 1.0])
    low = clear_of_table(grasp_pose(cam, centre, along, z, "top", depth_image=depth), DEFAULT.corners())
    assert abs(low.closing[1]) > 0.999
    assert free_fingers(cam, depth, low, DEFAULT) is low  # no place along the line clears the rim
    raised = raise_palm(cam, depth, low, DEFAULT)
    underside = low.position[2] + DEFAULT.finger_length - DEFAULT.tip_beyond
    assert raised.position[2] - low.position[2] == pytest.approx(0.07 - underside + FREE_MARGIN, abs=0.001)
    with GraspScene(0.8, [mug]) as scene:
        assert scene.trial(1, low).collided
        out = scene.trial(1, raised)
    assert not out.collided and out.held
    full = grasp_pose(cam, centre, along, z, "top", gripper=DEFAULT, depth_image=depth)  # the pipeline
    assert np.array_equal(full.position, raised.position) and np.array_equal(full.rotation, raised.rotation)
    high = GraspPose(low.position + np.array([0.0, 0.0, 0.05]), low.rotation)  # palm above the rim
    assert raise_palm(cam, depth, high, DEFAULT) is high
