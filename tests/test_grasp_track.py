"""The grasp track on the leaderboard (issue 42): grasp-eval --official, `leaderboard add
--grasps`, the checks that tie a grasp report to the entry's predictions, ground truth and the
official protocol, the table's grasp columns, and `check --rescore` re-running the protocol.

The official protocol is 100 scenes and 2 grasps an object; here it is shrunk to the fixture's
first 2 scenes and 1 grasp (the same code path, the constants patched) to keep the suite fast."""

import hashlib
import json

import pytest
from click.testing import CliRunner

from graspme_bench import leaderboard as lb
from graspme_bench.baselines import registry
from graspme_bench.cli import cli
from graspme_bench.grasp import evaluate
from graspme_bench.score.api import score_file


@pytest.fixture()
def small_protocol(monkeypatch):
    monkeypatch.setitem(evaluate.OFFICIAL, "scenes", 2)
    monkeypatch.setitem(evaluate.OFFICIAL, "grasps_per_object", 1)


@pytest.fixture()
def made(tmp_path, part_ds, small_protocol):
    """A board whose official part/test is the fixture; oracle and random predictions, their
    score reports and their official grasp reports."""
    root = tmp_path / "board"
    (root / "entries").mkdir(parents=True)
    digest = hashlib.sha256((part_ds / "annotations.json").read_bytes()).hexdigest()
    (root / "official.json").write_text(json.dumps({"part/test": digest}))
    out = {}
    runner = CliRunner()
    for name in ("oracle", "random"):
        p = tmp_path / f"{name}.json"
        p.write_text(json.dumps(registry.run(name, part_ds)))
        rep = tmp_path / f"{name}-report.json"
        rep.write_text(json.dumps(score_file(p, data=part_ds, log=lambda m: None)))
        g = tmp_path / f"{name}-grasps.json"
        r = runner.invoke(cli, ["grasp-eval", str(p), "--data", str(part_ds), "--official", "--workers", "1",
                                "--quiet", "--json", str(g)])
        assert r.exit_code == 0, r.output
        out[name] = (p, rep, g)
    return root, out


def test_an_entry_carries_its_grasp_figures_and_the_board_shows_them(made, part_ds):
    root, out = made
    _, rep, g = out["oracle"]
    r = CliRunner().invoke(cli, ["leaderboard", "add", str(rep), "--method", "Oracle", "--grasps", str(g),
                                 "--predictions", str(out["oracle"][0]), "--root", str(root)])
    assert r.exit_code == 0, r.output
    (_, entry), = lb.load_entries(root)
    grasps = entry["grasps"]
    report = json.loads(g.read_text())
    assert grasps["report_sha256"] == hashlib.sha256(g.read_bytes()).hexdigest()
    assert grasps["predictions_sha256"] == entry["predictions_sha256"]
    assert grasps["annotations_sha256"] == entry["dataset_sha256"] and grasps["scenes"] == 2
    f = grasps["figures"]
    truth = report["methods"]["ground_truth"]["overall"]
    assert f["ceiling_all"]["held"] == pytest.approx(100 * truth["held"] / truth["trials"], abs=0.01)
    # the oracle matches every object: its rate over all objects is its rate over the matched
    assert grasps["matched"] == grasps["objects"] == f["held_all"]["objects"] > 0
    assert f["held_all"]["held"] == f["held_matched"]["held"]
    assert lb.check(root) == []
    lb.render(root)
    page = (root / "README.md").read_text()
    row = next(line for line in page.splitlines() if line.startswith("| Oracle"))
    held = f["held_all"]
    assert f"{held['held']:.1f} ({held['ci95'][0]:.1f}-{held['ci95'][1]:.1f})" in row
    assert "grasps held % (all objects)" in page


def test_a_grasp_report_made_any_other_way_is_refused(made, part_ds, tmp_path):
    root, out = made
    runner = CliRunner()

    def add(rep, g):
        preds = rep.with_name(rep.name.replace("-report", ""))  # the predictions the report scored
        return runner.invoke(cli, ["leaderboard", "add", str(rep), "--method", "X", "--grasps", str(g),
                                   "--predictions", str(preds), "--root", str(root)])

    # another method's predictions
    r = add(out["oracle"][1], out["random"][2])
    assert r.exit_code == 2 and "other predictions" in r.output and len(r.output.strip().splitlines()) == 1
    # not the official protocol: more grasps an object
    other = tmp_path / "other.json"
    r = runner.invoke(cli, ["grasp-eval", str(out["oracle"][0]), "--data", str(part_ds), "--scenes", "2",
                            "--grasps-per-object", "2", "--class-agnostic", "--workers", "1", "--quiet",
                            "--json", str(other)])
    assert r.exit_code == 0, r.output
    r = add(out["oracle"][1], other)
    assert r.exit_code == 2 and "official protocol" in r.output
    # not a grasp report at all
    r = add(out["oracle"][1], out["oracle"][1])
    assert r.exit_code == 2 and "not a grasp-eval report" in r.output
    assert lb.load_entries(root) == []
    # --official fixes its options
    r = runner.invoke(cli, ["grasp-eval", str(out["oracle"][0]), "--data", str(part_ds), "--official",
                            "--grasps-per-object", "5", "--json", str(tmp_path / "x.json")])
    assert r.exit_code == 2 and "--official fixes --grasps-per-object" in r.output


def test_an_edited_grasp_figure_is_caught_and_rescore_runs_the_protocol_again(made, part_root, tmp_path):
    root, _ = made
    data = tmp_path / "rescore-data"
    data.mkdir()
    (data / "part").symlink_to(part_root, target_is_directory=True)
    runner = CliRunner()
    r = runner.invoke(cli, ["leaderboard", "remake-baselines", str(data), "--root", str(root),
                            "--workers", "1", "--no-clutter"])
    assert r.exit_code == 0, r.output
    paths = sorted((root / "entries").glob("part-test-*.json"))
    assert all("grasps" in json.loads(p.read_text()) for p in paths)
    r = runner.invoke(cli, ["leaderboard", "check", "--root", str(root), "--rescore", str(data),
                            "--workers", "2"])
    assert r.exit_code == 0 and r.output.count("same numbers") == 4, r.output  # another worker count
    assert "planners/part-test-depth-planner" in r.output  # the grasp planner re-run too

    entry = json.loads(paths[1].read_text())
    entry["grasps"]["figures"]["held_all"]["held"] += 5.0
    entry["entry_sha256"] = lb._digest(entry)
    paths[1].write_text(json.dumps(entry))
    assert lb.check(root) == []  # consistent on its face
    problems = lb.check(root, data)
    assert len(problems) == 1 and "grasp protocol re-run, figures differ" in problems[0]

    entry["grasps"]["predictions_sha256"] = "0" * 64
    entry["entry_sha256"] = lb._digest(entry)
    paths[1].write_text(json.dumps(entry))
    assert "other predictions than the ones scored" in lb.check(root)[0]


def test_a_grasp_planner_gets_an_entry_of_grasp_figures(made, part_ds, tmp_path):
    root, out = made
    runner = CliRunner()
    rects = tmp_path / "rects.json"
    r = runner.invoke(cli, ["baseline", "run", "depth-planner", "--data", str(part_ds), "-o", str(rects)])
    assert r.exit_code == 0 and json.loads(rects.read_text())["format"] == "rectangles", r.output
    g = tmp_path / "planner-grasps.json"
    r = runner.invoke(cli, ["grasp-eval", str(rects), "--data", str(part_ds), "--official", "--workers", "1",
                            "--quiet", "--json", str(g)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(cli, ["leaderboard", "add-planner", str(g), "--method", "My planner",
                            "--root", str(root)])
    assert r.exit_code == 0, r.output
    (path,) = (root / "planners").glob("*.json")
    entry = json.loads(path.read_text())
    assert entry["grasps"]["kind"] == "rectangles"
    assert entry["predictions_sha256"] == hashlib.sha256(rects.read_bytes()).hexdigest()
    assert lb.check(root) == []
    lb.render(root)
    page = (root / "README.md").read_text()
    assert "Grasp planners on part" in page and "| My planner | test | rectangles |" in page
    # a manifold method's grasp report is not a planner's, and an edited planner entry is caught
    r = runner.invoke(cli, ["leaderboard", "add-planner", str(out["oracle"][2]), "--method", "X",
                            "--root", str(root)])
    assert r.exit_code == 2 and "not of a grasp planner's file" in r.output
    entry["grasps"]["figures"]["held_all"]["held"] = 99.0
    path.write_text(json.dumps(entry))
    assert "entry_sha256" in lb.check(root)[0]
