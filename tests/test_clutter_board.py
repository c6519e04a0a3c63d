"""Clutter figures on the leaderboard: `leaderboard add --clutter`, the checks that tie a clutter
report to the official protocol and the entry's ground truth and baseline, the tables, the site,
and `check --rescore` running it again.

The official protocol is the first 50 test scenes; here it is shrunk to the fixture's first 2
(the same code path, the constant patched) to keep the suite fast."""

import hashlib
import json

import pytest
from click.testing import CliRunner

from graspme_bench import leaderboard as lb
from graspme_bench.baselines import registry
from graspme_bench.cli import cli
from graspme_bench.grasp import clutter as cl
from graspme_bench.score.api import score_file


@pytest.fixture()
def board(tmp_path, part_ds, monkeypatch):
    monkeypatch.setitem(cl.OFFICIAL, "scenes", 2)
    root = tmp_path / "board"
    (root / "entries").mkdir(parents=True)
    digest = hashlib.sha256((part_ds / "annotations.json").read_bytes()).hexdigest()
    (root / "official.json").write_text(json.dumps({"part/test": digest}))
    p = tmp_path / "oracle.json"
    p.write_text(json.dumps(registry.run("oracle", part_ds)))
    rep = tmp_path / "report.json"
    rep.write_text(json.dumps(score_file(p, data=part_ds, log=lambda m: None)))
    return root, rep


def _clutter(tmp_path, part_ds, name, *extra):
    out = tmp_path / name
    r = CliRunner().invoke(cli, ["clutter", "oracle", "--data", str(part_ds), "--scenes", "2",
                                 "--workers", "1", "--quiet", "--json", str(out), *extra])
    assert r.exit_code == 0, r.output
    return out


def _add(root, rep, c):
    return CliRunner().invoke(cli, ["leaderboard", "add", str(rep), "--method", "Oracle", "--clutter", str(c),
                                    "--predictions", str(rep.with_name("oracle.json")), "--root", str(root)])


def test_an_entry_carries_its_clutter_figures_and_the_board_shows_them(board, tmp_path, part_ds):
    from graspme_bench.board_site import build_site

    root, rep = board
    c = _clutter(tmp_path, part_ds, "c.json")
    r = _add(root, rep, c)
    assert r.exit_code == 0, r.output
    (_, entry), = lb.load_entries(root)
    report = json.loads(c.read_text())
    got = entry["clutter"]
    assert got["report_sha256"] == hashlib.sha256(c.read_bytes()).hexdigest()
    assert got["annotations_sha256"] == entry["dataset_sha256"] and got["scenes"] == 2
    o = report["overall"]
    assert got["figures"]["dr"] == {"value": round(100 * o["dr"], 2),
                                    "ci95": [round(100 * v, 2) for v in o["dr_ci95"]]}
    assert got["figures"]["attempts_per_object"]["value"] == round(o["attempts_per_object"], 2)
    assert got["plugin"]["name"] == "oracle" and lb.check(root) == []
    md = lb.render(root).read_text()
    assert "Clearing the table (part" in md and f"{100 * o['dr']:.1f} (" in md
    site = build_site(tmp_path / "site", root, images=0).parent
    page = next((site / "entries").glob("*oracle.html")).read_text()
    assert "<h2>Clearing the table</h2>" in page and f"{got['figures']['gsr']['value']:.1f} (" in page
    assert 'id="clutter"' in (site / "part.html").read_text()


def test_a_clutter_report_made_otherwise_is_refused(board, tmp_path, part_ds):
    root, rep = board
    fewer = tmp_path / "fewer.json"
    r = CliRunner().invoke(cli, ["clutter", "oracle", "--data", str(part_ds), "--scenes", "1",
                                 "--workers", "1", "--quiet", "--json", str(fewer)])
    assert r.exit_code == 0
    other = _clutter(tmp_path, part_ds, "seed.json", "--grasp-seed", "1")
    good = json.loads(_clutter(tmp_path, part_ds, "good.json").read_text())
    elsewhere = tmp_path / "elsewhere.json"
    moved = {**good["ground_truth"], "annotations_sha256": "0" * 64}
    elsewhere.write_text(json.dumps({**good, "ground_truth": moved}))
    old = tmp_path / "old.json"
    old.write_text(json.dumps({**good, "clutter_version": "0.9"}))
    for path, says in ((fewer, "does not cover the official first 2 scenes"),
                       (other, "not made with the official settings"),
                       (elsewhere, "made on other ground truth than the entry's"),
                       (old, "of protocol 0.9, not 1.0"),
                       (rep, "is not a clutter report")):
        r = _add(root, rep, path)
        assert r.exit_code != 0 and "not added: " in r.output and says in r.output, (path.name, r.output)
    assert lb.load_entries(root) == []


def test_check_rescore_runs_the_baselines_clutter_again(board, tmp_path, part_root, monkeypatch):
    monkeypatch.setitem(cl.OFFICIAL, "scenes", 1)  # three entries, each run three times: one scene
    root, _ = board
    written = lb.remake_baseline_entries(part_root, root, log=lambda m: None, grasps=False, workers=1)
    assert len(written) == 3 and all("clutter" in json.loads(p.read_text()) for p in written)
    assert lb.check(root, part_root, workers=1) == []
    path = next(p for p in written if "axis" in p.name)
    e = json.loads(path.read_text())
    e["clutter"]["figures"]["dr"]["value"] += 1.0  # a figure edited, the digest made to fit
    e["entry_sha256"] = lb._digest(e)
    path.write_text(json.dumps(e))
    problems = lb.check(root, part_root, workers=1)
    assert problems and "clutter re-run, figures differ" in problems[0]
    # kept: an unchanged baseline's clutter figures are not run again
    e["clutter"]["figures"]["dr"]["value"] -= 1.0
    e["entry_sha256"] = lb._digest(e)
    path.write_text(json.dumps(e))
    calls = []
    original = lb._clutter_of
    lb._clutter_of = lambda *a, **k: calls.append(a) or original(*a, **k)
    try:
        lb.remake_baseline_entries(part_root, root, log=lambda m: None, grasps=False, workers=1, keep=True)
    finally:
        lb._clutter_of = original
    assert calls == [] and lb.check(root) == []


def test_a_hand_edited_clutter_figure_is_named_and_shown_as_missing(board, tmp_path, part_ds):
    from graspme_bench.board_site import build_site

    root, rep = board
    assert _add(root, rep, _clutter(tmp_path, part_ds, "c.json")).exit_code == 0
    (path, e), = lb.load_entries(root)
    e["clutter"]["figures"]["gsr"] = {"value": "<b>99</b>", "ci95": [0, 1]}
    e["entry_sha256"] = lb._digest(e)
    path.write_text(json.dumps(e))
    assert lb.check(root) == [f"{path.name}: its clutter figures are not numbers with a 95 % interval"]
    # what check refuses is published nowhere: left out of the README and the site, and named
    said = []
    md = lb.render(root, log=said.append).read_text()
    assert "<b>99</b>" not in md and e["method"] not in md and any(path.name in m for m in said)
    index = build_site(tmp_path / "site", root, images=0)
    assert "<b>99</b>" not in index.read_text() and path.name in index.read_text()
    assert list((index.parent / "entries").glob("*.html")) == []
