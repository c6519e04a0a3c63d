"""`clutter`: the loop that clears a table one grasp at a time. The first image it shows is the
dataset's; a plugin sees each scene as it now stands; the report is the same to the byte in any
order and worker count; the stopping rules and the figures are what the docs say."""

import json

import numpy as np
import pytest
from click.testing import CliRunner
from scipy import ndimage

from graspme_bench.baselines.axis import axis_points
from graspme_bench.baselines.oracle import plugin as oracle
from graspme_bench.cli import cli
from graspme_bench.dataset.layout import read_annotations, read_image
from graspme_bench.errors import GraspmeError
from graspme_bench.grasp import clutter as cl
from graspme_bench.grasp import clutter_world as world
from graspme_bench.grasp.geometry import Camera
from graspme_bench.sim.physics import Simulator


@pytest.fixture(scope="module")
def sim():
    with Simulator(renderer="tiny") as s:
        yield s


def test_the_first_image_shown_is_the_datasets_image_with_its_ground_truth(part_ds, sim):
    coco = read_annotations(part_ds)
    _, jobs = cl.scene_jobs(part_ds, list(range(4)))
    for index, stage, pieces in jobs:
        obs, inst = world.observe(sim, stage, pieces, index, 0)
        im = stage.image
        rgb = np.asarray(read_image(part_ds, im["file_name"]).convert("RGB"))
        seg = np.asarray(read_image(part_ds, im["segmentation_file"]))
        depth = np.asarray(read_image(part_ds, im["depth_file"]), float) * im["depth_scale"] / 1000
        # rebuilt from the poses the index stores to 1e-9 m: the odd pixel may round the other way
        assert (obs.rgb != rgb).any(axis=2).mean() < 1e-3, index
        assert (inst != seg).mean() < 1e-3
        assert (obs.depth != depth).mean() < 1e-3  # in the PNG's 0.1 mm steps, as a reader sees it
        truth = sorted((a for a in coco["annotations"] if a["image_id"] == im["id"]), key=lambda a: a["id"])
        got = sorted(obs.truth, key=lambda a: a["id"])
        assert [a["id"] for a in got] == [a["id"] for a in truth]
        for a, b in zip(got, truth, strict=True):
            assert a["category_id"] == b["category_id"] and a["segmentation_id"] == b["segmentation_id"]
            assert np.allclose(a["bbox"], b["bbox"], atol=1.01) and abs(a["area"] - b["area"]) <= 3
            assert np.allclose(a["keypoints"], b["keypoints"], atol=1e-3)


# -- a plugin that sees only the image -------------------------------------------------------

class DepthBlobs:
    """Objects read off the image alone: pixels the depth image lifts more than 5 mm above the
    table, split into connected blobs; k keypoints along each blob's axis, the smallest first.
    It records what it was shown."""

    name = "depth-blobs"
    description = "blobs of the depth image"
    options = ()

    def __init__(self):
        self.shown = []

    def image_predictor(self, subset_dir, options):
        return self.predict

    def predict(self, obs):
        cam = Camera(np.asarray(obs.image["K"], float), np.asarray(obs.image["world_to_camera"], float))
        h, w = obs.depth.shape
        vs, us = np.mgrid[0:h, 0:w]
        uv = np.stack([us.ravel() + 0.5, vs.ravel() + 0.5], axis=1)
        height = cam.lift(uv, obs.depth.ravel())[:, 2].reshape(h, w)
        mask = (height > 0.005) & (obs.depth < float(obs.image["far"]) * 0.999)
        blobs, n = ndimage.label(mask)
        self.shown.append((obs.scene_index, obs.attempt, mask.copy(), obs.rgb.copy()))
        cat = obs.categories[0]
        K = len(cat["keypoints"])
        k = int(cat.get("num_object_keypoints", K))
        out = []
        for b in range(1, n + 1):
            ys, xs = np.nonzero(blobs == b)
            if len(ys) < 12:
                continue
            pts = axis_points(np.stack([xs, ys], axis=1) + 0.5, k, cat.get("manifold", "line"))
            kps = np.zeros((K, 3))
            kps[:k, :2], kps[:k, 2] = pts, 2
            out.append({"image_id": obs.image_id, "category_id": cat["id"], "score": 1.0 / len(ys),
                        "keypoints": kps.reshape(-1).round(3).tolist()})
        return out


def test_a_plugin_sees_each_scene_as_it_now_stands(complex_ds):
    plugin = DepthBlobs()
    report = cl.clutter(plugin, complex_ds, scenes=2, workers=1)
    assert report["overall"]["removed"] >= 2  # the loop takes objects off on image-only predictions
    shown = {(s, a): (m, rgb) for s, a, m, rgb in plugin.shown}
    checked = 0
    for scene in report["scenes"]:
        for t in scene["attempts"]:
            nxt = (scene["index"], t["attempt"] + 1)
            if not t["held"] or nxt not in shown:
                continue
            before, after = shown[(scene["index"], t["attempt"])], shown[nxt]
            # what the object covered is table now: fewer object pixels, the image changed there
            assert after[0].sum() < before[0].sum()
            gone = before[0] & ~after[0]
            assert gone.sum() > 20 and (before[1][gone] != after[1][gone]).any(axis=1).mean() > 0.5
            checked += 1
    assert checked >= 1


# -- determinism -----------------------------------------------------------------------------

def test_the_report_is_the_same_to_the_byte_in_reverse_and_in_two_workers(part_ds):
    forward = cl.clutter("oracle", part_ds, scenes=3, workers=2)
    backward = cl.clutter(oracle, part_ds, indices=[2, 1, 0], workers=1)
    assert json.dumps(forward) == json.dumps(backward)
    one_by_one = [cl.clutter(oracle, part_ds, indices=[i], workers=1)["scenes"][0] for i in (2, 0, 1)]
    assert json.dumps(sorted(one_by_one, key=lambda s: s["index"])) == json.dumps(forward["scenes"])
    assert forward["overall"]["attempts"] > 0


# -- the rules and the figures ---------------------------------------------------------------

def _scripted(monkeypatch, outcomes):
    """world.attempt replaced by a script: True takes the first object away, False changes
    nothing, "fell" knocks the first object off the table (a failed attempt)."""
    script = iter(outcomes)

    def attempt(sim, stage, pieces, grasp):
        step = next(script)
        if step == "fell":
            return world.Result((), (pieces[0].instance_id,), False, pieces[1:])
        if step:
            return world.Result((pieces[0].instance_id,), (), False, pieces[1:])
        return world.Result((), (), False, pieces)
    monkeypatch.setattr(world, "attempt", attempt)


def test_an_object_knocked_off_the_table_is_not_taken_away(monkeypatch, part_ds):
    _scripted(monkeypatch, ["fell", True] + [True] * 20)
    r = cl.clutter(oracle, part_ds, indices=[0], workers=1)
    s = r["scenes"][0]
    assert len(s["fell"]) == 1 and s["stop"] == "clear" and len(s["removed"]) == s["objects"] - 1
    o = r["overall"]
    assert o["fell"] == 1 and o["removed"] == s["objects"] - 1 and o["successes"] == o["attempts"] - 1
    assert o["dr"] == pytest.approx((s["objects"] - 1) / s["objects"])
    fallen = next(iter(s["fell"].values()))
    f = r["per_category"][fallen]
    assert f["removed"] == f["objects"] - 1


@pytest.mark.parametrize("outcomes, stop, tries", [
    ([True] * 9, "clear", None),  # one attempt an object
    ([False, False, False, True], "failures", 3),
    ([False, False, True] * 9, "attempts", None),  # never 3 failures in a row: 2 tries an object
])
def test_a_scene_ends_by_its_rules(monkeypatch, part_ds, sim, outcomes, stop, tries):
    _, jobs = cl.scene_jobs(part_ds, [0])
    n = len(jobs[0][2])
    _scripted(monkeypatch, outcomes)
    predict = oracle.image_predictor(part_ds, {})
    s = cl.clear_scene(predict, sim, jobs[0], 0, "top", "oracle")
    assert s["stop"] == stop
    expected = {"clear": n, "failures": 3, "attempts": 2 * n}[stop] if tries is None else tries
    assert len(s["attempts"]) == expected
    if stop == "attempts":
        assert len(s["removed"]) == 2 * n // 3 and s["left"]


def test_a_scene_with_nothing_predicted_ends_at_once(part_ds, sim):
    _, jobs = cl.scene_jobs(part_ds, [0])
    s = cl.clear_scene(lambda obs: [], sim, jobs[0], 0, "top", "none")
    assert s["stop"] == "nothing predicted" and s["attempts"] == [] and len(s["left"]) == s["objects"]


def test_figures_are_the_counts_of_the_attempts_and_their_intervals_hold_them(part_ds):
    r = cl.clutter(oracle, part_ds, scenes=4, workers=1)
    scenes = r["scenes"]
    tries = [t for s in scenes for t in s["attempts"]]
    o = r["overall"]
    assert o["attempts"] == len(tries) and o["successes"] == sum(t["success"] for t in tries)
    assert o["objects"] == sum(s["objects"] for s in scenes)
    assert o["removed"] == sum(len(s["removed"]) for s in scenes)
    assert o["gsr"] == pytest.approx(o["successes"] / o["attempts"])
    assert o["dr"] == pytest.approx(o["removed"] / o["objects"])
    assert o["attempts_per_object"] == pytest.approx(o["attempts"] / o["objects"])
    for key in ("gsr", "dr", "attempts_per_object"):
        lo, hi = o[f"{key}_ci95"]
        assert lo - 1e-4 <= o[key] <= hi + 1e-4
    per = r["per_category"]
    assert sum(f["objects"] for f in per.values()) == o["objects"]
    assert sum(f["removed"] for f in per.values()) == o["removed"]
    assert sum(f["attempts"] for f in per.values()) == sum(t["target_category"] is not None for t in tries)
    # what was taken away is what the attempts held; every object is taken, fell, or left
    for s in scenes:
        held = sorted(str(i) for t in s["attempts"] for i in t["held"])
        assert held == sorted(s["removed"])
        assert len(s["removed"]) + len(s["fell"]) + len(s["left"]) == s["objects"]
    assert sum(o["stops"].values()) == len(scenes)


# -- bad input -------------------------------------------------------------------------------

class Stale:
    """A plugin that answers every image of a scene with what it predicted on the first."""

    name = "stale"
    description = "predictions cached by image id"
    options = ()

    def image_predictor(self, subset_dir, options):
        cache = {}
        inner = oracle.image_predictor(subset_dir, options)
        return lambda obs: cache.setdefault(obs.image_id, inner(obs))


def test_a_prediction_for_an_object_already_taken_away_is_refused(part_ds):
    with pytest.raises(GraspmeError, match=r"stale: scene \d+, attempt [1-9]\d*: record \d+ is a prediction "
                                           r"for object \d+, which is taken away at attempt \d+"):
        cl.clutter(Stale(), part_ds, scenes=3, workers=1)


@pytest.mark.parametrize("record, says", [
    ({"category_id": 1, "score": True, "keypoints": None}, "score True, not a finite number"),
    ({"category_id": 99, "score": 1.0}, "category_id 99, not one of the subset's"),
    ({"category_id": 1, "score": 1.0, "keypoints": [1.0, 2.0]}, "keypoints are not"),
    ("x", "record 0 is str, not an object"),
])
def test_a_malformed_record_gets_one_line(part_ds, record, says):
    class Bad:
        name, description, options = "bad", "bad", ()

        def image_predictor(self, subset_dir, options):
            return lambda obs: [record]
    with pytest.raises(GraspmeError, match=says):
        cl.clutter(Bad(), part_ds, scenes=1, workers=1)


def test_the_command_refuses_in_one_line(part_ds, tmp_path):
    runner = CliRunner()
    for args, says in (
        (["clutter", "depth-planner", "--data", str(part_ds)], "has no per-image hook"),
        (["clutter", "oracle", "--data", str(part_ds), "--scenes", "8"], "--scenes 8: "),
        (["clutter", "random", "--data", str(part_ds), "--boxes", str(tmp_path / "x.json"), "--scenes", "1"],
         "leave out --boxes"),
        (["clutter", "nosuch", "--data", str(part_ds)], "unknown baseline"),
    ):
        res = runner.invoke(cli, args)
        assert res.exit_code == 2 and says in res.output, (args, res.output)  # as docs/GRASPING.md says
        assert "Traceback" not in res.output and len(res.output.strip().splitlines()) == 1, res.output


def test_the_command_writes_the_report_it_prints(part_ds, tmp_path):
    out = tmp_path / "c.json"
    res = CliRunner().invoke(cli, ["clutter", "axis", "--data", str(part_ds), "--scenes", "2",
                                   "--workers", "1", "--quiet", "--json", str(out)])
    assert res.exit_code == 0, res.output
    report = json.loads(out.read_text())
    assert report["plugin"] == {"name": "axis", "options": {"boxes": None, "masks": "ground_truth"},
                                "files_sha256": {}}
    overall = next(line for line in res.output.splitlines() if line.startswith("all "))
    assert f"{100 * report['overall']['dr']:.1f}" in overall
    assert report == json.loads(json.dumps(cl.clutter("axis", part_ds, scenes=2, workers=1)))
