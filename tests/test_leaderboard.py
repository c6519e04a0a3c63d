"""leaderboard add / render / check round-trip, and check catches a tampered entry."""

import hashlib
import json

import pytest
from click.testing import CliRunner
from hostile_strings import ACCEPTED, REFUSED
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from graspme_bench import leaderboard as lb
from graspme_bench.baselines import registry
from graspme_bench.baselines.oracle import plugin as oracle
from graspme_bench.baselines.random_keypoints import plugin as random_baseline
from graspme_bench.cli import cli
from graspme_bench.errors import GraspmeError
from graspme_bench.score.api import score_file


@pytest.fixture()
def board(tmp_path, part_ds):
    """A leaderboard folder whose 'official' part/test is the test fixture's ground truth."""
    root = tmp_path / "board"
    (root / "entries").mkdir(parents=True)
    digest = hashlib.sha256((part_ds / "annotations.json").read_bytes()).hexdigest()
    (root / "official.json").write_text(json.dumps({"part/test": digest}))
    reports = {}
    for plugin in (oracle, random_baseline):
        p = tmp_path / f"{plugin.name}.json"
        p.write_text(json.dumps(registry.run(plugin, part_ds)))
        r = tmp_path / f"{plugin.name}-report.json"
        r.write_text(json.dumps(score_file(p, data=part_ds, log=lambda m: None)))
        reports[plugin.name] = r
    return root, reports


def _p(report):
    """The predictions file a fixture report scored (an entry keeps it)."""
    return report.with_name(report.name.replace("-report", ""))


def test_add_render_check_round_trip(board):
    root, reports = board
    runner = CliRunner()
    for name, method in (("random", "Random (GT boxes)"), ("oracle", "Oracle")):
        r = runner.invoke(cli, ["leaderboard", "add", str(reports[name]),
                                "--predictions", str(_p(reports[name])), "--method", method,
                                "--root", str(root), "--config", "test"])
        assert r.exit_code == 0, r.output
    entries = lb.load_entries(root)
    assert len(entries) == 2 and {e["method"] for _, e in entries} == {"Oracle", "Random (GT boxes)"}
    r = runner.invoke(cli, ["leaderboard", "check", "--root", str(root)])
    assert r.exit_code == 0 and "2 entries, all valid" in r.output
    assert runner.invoke(cli, ["leaderboard", "render", "--root", str(root)]).exit_code == 0
    page = (root / "README.md").read_text()
    part = page.split("## part")[1].split("## unseen")[0]
    assert part.index("Oracle") < part.index("Random")  # ranked by AP_manifold class-agnostic
    assert "## simple" in page and "No entries yet" in page
    assert Image.open(root / "part.png").size[0] > 100


def test_check_catches_a_tampered_entry(board):
    root, reports = board
    path = lb.add(reports["random"], predictions_path=_p(reports["random"]), method="Random", root=root)
    entry = json.loads(path.read_text())
    entry["report"]["metrics"]["AP_kp"] = 99.0
    path.write_text(json.dumps(entry))
    r = CliRunner().invoke(cli, ["leaderboard", "check", "--root", str(root)])
    assert r.exit_code == 1 and path.name in r.output and "entry_sha256" in r.output


def test_entries_on_unofficial_data_are_refused(board, tmp_path):
    root, reports = board
    (root / "official.json").write_text(json.dumps({"part/test": "0" * 64}))
    with pytest.raises(GraspmeError, match="not scored on the official part/test .*holds 7 of the official "
                                           "4,000 scenes; make the whole subset"):
        lb.add(reports["oracle"], predictions_path=_p(reports["oracle"]), method="Oracle", root=root)


def test_the_shipped_leaderboard_is_valid():
    """Every committed entry passes check (schema, digest, official ground truth, metric version)."""
    entries = lb.load_entries()
    assert entries, "the leaderboard ships the oracle and random entries"
    assert lb.check() == []
    splits = {(e["split"], e["method"]) for _, e in entries}
    for split in ("simple", "complex", "part", "unseen"):
        assert (split, "Oracle (ground truth)") in splits and (split, "Random (ground-truth boxes)") in splits


def test_rescore_remakes_and_rescores_reproducible_entries(board, part_root):
    """remake-baselines writes reproducible oracle/random entries; check --rescore makes their
    predictions again and re-scores them: a number edited with its digest made to match (which
    the plain check cannot see) is caught, and so is a baseline that now predicts otherwise."""
    root, _ = board
    data = part_root.parent / "rescore-data"
    if not data.exists():
        data.mkdir()
        (data / "part").symlink_to(part_root, target_is_directory=True)
    runner = CliRunner()
    r = runner.invoke(cli, ["leaderboard", "remake-baselines", str(data), "--root", str(root), "--no-grasps",
                            "--no-clutter"])
    assert r.exit_code == 0, r.output
    paths = sorted((root / "entries").glob("part-test-*.json"))
    assert [p.name for p in paths] == ["part-test-axis-ground-truth-masks.json",
                                       "part-test-oracle-ground-truth.json",
                                       "part-test-random-ground-truth-boxes.json"]
    r = runner.invoke(cli, ["leaderboard", "check", "--root", str(root), "--rescore", str(data)])
    assert r.exit_code == 0, r.output
    assert r.output.count("same numbers") == 3 and "3 entries, all valid" in r.output

    paths = paths[1:]  # the oracle and random entries
    entry = json.loads(paths[1].read_text())
    entry["report"]["metrics"]["mDist"] -= 1.0  # a better number than the predictions give
    entry["entry_sha256"] = lb._digest(entry)
    paths[1].write_text(json.dumps(entry))
    assert lb.check(root) == []  # consistent on its face
    problems = lb.check(root, data)
    assert len(problems) == 1 and "mDist" in problems[0] and paths[1].name in problems[0]

    entry["report"]["metrics"]["mDist"] += 1.0  # back as scored; now one category's figure
    cat = sorted(entry["report"]["per_category"])[0]
    entry["report"]["per_category"][cat]["IoU_clip"] += 5.0
    entry["entry_sha256"] = lb._digest(entry)
    paths[1].write_text(json.dumps(entry))
    problems = lb.check(root, data)
    assert len(problems) == 1 and "per_category differ" in problems[0] and cat in problems[0]
    entry["report"]["per_category"][cat]["IoU_clip"] -= 5.0
    zero = next(k for k, v in entry["report"]["metrics"].items() if v == 0)  # random's AP_kp, ...
    entry["report"]["metrics"][zero] = False  # == 0 in Python; not the same number in JSON
    entry["entry_sha256"] = lb._digest(entry)
    paths[1].write_text(json.dumps(entry))
    assert "metrics differ" in lb.check(root, data)[0]

    entry["reproduce"]["options"]["seed"] = 1  # other predictions than the ones scored
    entry["entry_sha256"] = lb._digest(entry)
    paths[1].write_text(json.dumps(entry))
    assert "makes other predictions" in lb.check(root, data)[0]


def test_add_refuses_a_predictions_file(board, tmp_path):
    root, _ = board
    p = tmp_path / "preds.json"
    p.write_text(json.dumps([{"image_id": 2000000, "category_id": 1, "score": 1.0, "bbox": [0, 0, 1, 1]}]))
    r = CliRunner().invoke(cli, ["leaderboard", "add", str(p), "--method", "M", "--root", str(root)])
    assert r.exit_code == 2 and "not a score report" in r.output and "Traceback" not in r.output


def test_record_official_takes_only_complete_verified_official_data(board, part_root, tmp_path,
                                                                    monkeypatch):
    """record-official refuses data that is not the official make (here 128 px) and official
    data that lacks scenes, in one line each, leaving official.json as it was; given a complete
    verified subset it records the SHA-256 of its annotations.json and keeps the other rows."""
    from graspme_bench.generate import Request, generate
    from graspme_bench.specs.split import SplitSpec

    root, _ = board
    before = (root / "official.json").read_bytes()
    runner = CliRunner()
    r = runner.invoke(cli, ["leaderboard", "record-official", str(part_root), "--root", str(root)])
    assert r.exit_code == 2 and "not verified official data" in r.output
    assert len(r.output.strip().splitlines()) == 1 and (root / "official.json").read_bytes() == before

    data = tmp_path / "unseen"  # the first 2 official test scenes: 512 px, seed 0, as the lock has
    generate(Request(split="unseen", seed=0, subsets=("test",), scenes=2, workers=1, out=data),
             progress=False, log=lambda m: None)
    r = runner.invoke(cli, ["leaderboard", "record-official", str(data), "--root", str(root)])
    assert r.exit_code == 2 and "has 2 of its" in r.output, r.output
    assert (root / "official.json").read_bytes() == before

    real = SplitSpec.subset_size
    monkeypatch.setattr(SplitSpec, "subset_size",
                        lambda self, s: 2 if self.name == "unseen" else real(self, s))
    r = runner.invoke(cli, ["leaderboard", "record-official", str(data), "--root", str(root)])
    assert r.exit_code == 0, r.output
    table = json.loads((root / "official.json").read_text())
    digest = hashlib.sha256((data / "test" / "annotations.json").read_bytes()).hexdigest()
    assert table == {**json.loads(before), "unseen/test": digest}


def _leaves(x, path=()):
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from _leaves(v, (*path, i))
    else:
        yield path


def _edited(entry: dict, path: tuple, value):
    e = json.loads(json.dumps(entry))
    node = e
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return e


_SHIPPED = sorted((lb.board_dir() / "entries").glob("*.json"))


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(_SHIPPED), st.data())
def test_any_edit_of_a_shipped_entry_is_caught(path, data):
    """Any one value of an entry changed by hand (its digest left as it was) is refused; and the
    fields that say what it was scored on, changed with the digest made to match, still are."""
    entry = json.loads(path.read_bytes())
    official = lb.official_digests()
    assert lb.check_entry(entry, official) == []
    leaves = [p for p in _leaves(entry) if p != ("entry_sha256",)]
    where = data.draw(st.sampled_from(leaves))
    old = entry
    for k in where:
        old = old[k]
    values = st.one_of(st.integers(-5, 10**6), st.floats(allow_nan=False, width=32), st.text(max_size=8),
                       st.booleans(), st.none())
    new = data.draw(values.filter(lambda v: v != old or type(v) is not type(old)))
    assert lb.check_entry(_edited(entry, where, new), official), where
    ident = data.draw(st.sampled_from(["dataset_sha256", "split_spec_sha256", "seed", "metric_version",
                                       "predictions_sha256", "split", "subset"]))
    forged = _edited(entry, (ident,), data.draw(st.text(min_size=1, max_size=8)) if ident != "seed" else 1)
    forged["entry_sha256"] = lb._digest(forged)
    assert lb.check_entry(forged, official), ident


def test_one_mode_ranks_every_table_and_earlier_versions_are_refused(board):
    """The table ranks by AP_manifold class-agnostic whatever mode an entry was scored in (a
    per-class report and a class-agnostic one of the same predictions rank alike), shows the
    per-class one beside it; an entry of an earlier metric version (1.3) is refused by check
    (since 1.4 every entry keeps its predictions and is scored again: `leaderboard rescore`),
    and a report of another version cannot be added."""
    root, reports = board
    agnostic = json.loads(reports["random"].read_text())
    assert agnostic["ranking"]["mode"] == "class_agnostic"
    lb.add(reports["random"], predictions_path=_p(reports["random"]), method="Random per class", root=root)
    lb.add(reports["oracle"], predictions_path=_p(reports["oracle"]), method="Oracle", root=root)
    lb.render(root)
    page = (root / "README.md").read_text().split("## part")[1]
    rows = [x for x in page.splitlines() if x.startswith("| ")]
    assert [r.split("|")[1].strip() for r in rows[2:]] == ["Oracle", "Random per class"]
    old = lb.make_entry(dict(json.loads(reports["oracle"].read_text()), metric_version="1.3"), "Old")
    old["entry_sha256"] = lb._digest(old)
    assert lb.check_entry(old, lb.official_digests(root)) == [
        f"metric version 1.3 is not the scorer's {lb.METRIC_VERSION}; re-score"]
    (root / "entries" / "part-test-old.json").write_text(json.dumps(old))
    assert any("part-test-old.json: metric version 1.3" in p for p in lb.check(root))
    stale = root / "stale.json"
    stale.write_text(json.dumps(dict(agnostic, metric_version="1.3")))
    with pytest.raises(GraspmeError, match="metric version 1.3"):
        lb.add(stale, "Stale", root=root, predictions_path=_p(reports["random"]))
    forged = dict(old, metric_version=lb.METRIC_VERSION)
    forged["entry_sha256"] = lb._digest(forged)
    assert "not its report's" in lb.check_entry(forged, lb.official_digests(root))[0]


def test_rescoring_on_an_incomplete_subset_says_so_and_how_to_make_it(part_root):
    """7 of Part's 4,000 test scenes on disk: not 'another ground truth' but 'N of M, generate'."""
    entry = next(e for p, e in lb.load_entries() if p.name == "part-test-oracle-ground-truth.json")
    problems = lb.rescore_entry(entry, part_root / "test")
    assert len(problems) == 1 and "holds 7 of the 4,000 scenes" in problems[0]
    assert "graspme-bench generate --split part --seed 0 --subset test" in problems[0]


def test_an_entry_keeps_its_floor_and_the_board_shows_it_under_it(board, tmp_path, part_ds):
    """`leaderboard add --floor`: the random-in-its-boxes report, kept (covered by the digest) and
    shown right under its method; a floor scored on other ground truth or unlike is refused."""
    root, reports = board
    runner = CliRunner()
    r = runner.invoke(cli, ["leaderboard", "add", str(reports["oracle"]),
                            "--predictions", str(_p(reports["oracle"])), "--method", "Oracle",
                            "--root", str(root), "--floor", str(reports["random"])])
    assert r.exit_code == 0, r.output
    (path, entry), = lb.load_entries(root)
    floor = json.loads(reports["random"].read_text())
    assert entry["floor"]["metrics"] == floor["metrics"]
    assert entry["floor"]["predictions_sha256"] == floor["predictions"]["sha256"]
    assert lb.check_entry(entry, lb.official_digests(root)) == []
    tampered = dict(entry, floor=dict(entry["floor"], metrics=dict(floor["metrics"], AP_kp=99.0)))
    assert "entry_sha256" in lb.check_entry(tampered, lb.official_digests(root))[0]
    lb.render(root)
    rows = [x for x in (root / "README.md").read_text().splitlines() if x.startswith("| ")]
    i = next(k for k, x in enumerate(rows) if x.startswith("| Oracle"))
    assert rows[i + 1].startswith("| ↳ random keypoints in its boxes")
    cells = [c.strip() for c in rows[i + 1].split("|")]
    n = len(lb.RANK_COLUMNS)
    assert cells[3:3 + n] == [lb._fmt(floor["ranking"], k) for k, _ in lb.RANK_COLUMNS]
    assert cells[3 + n:3 + n + len(lb.COLUMNS)] == [lb._fmt(floor["metrics"], k) for k, _ in lb.COLUMNS]
    unlike = json.loads(reports["random"].read_text())
    unlike["class_agnostic"] = not unlike.get("class_agnostic")
    (tmp_path / "unlike.json").write_text(json.dumps(unlike))
    r = runner.invoke(cli, ["leaderboard", "add", str(reports["oracle"]),
                            "--predictions", str(_p(reports["oracle"])), "--method", "Oracle 2",
                            "--root", str(root), "--floor", str(tmp_path / "unlike.json")])
    assert r.exit_code == 2 and "floor" in r.output


def _cells_of(row: str) -> list[str]:
    import re

    return re.split(r"(?<!\\)\|", row.strip().strip("|"))


@pytest.mark.parametrize("text", ACCEPTED)
def test_a_hostile_name_renders_as_text(board, text):
    """Markdown and HTML in an entry's strings are shown, never run: the table keeps its columns,
    no raw tag reaches the page, and no link is made but to the entry's http(s) url."""
    root, reports = board
    path = lb.add(reports["oracle"], predictions_path=_p(reports["oracle"]), method=text,
                  url="https://example.org/a_(b)", config=text, root=root)
    assert lb.check(root) == []
    lb.render(root)
    page = (root / "README.md").read_text()
    header = next(line for line in page.splitlines() if line.startswith("| method |"))
    row = next(line for line in page.splitlines() if "example.org" in line)
    assert len(_cells_of(row)) == len(_cells_of(header))  # no | of the name split the row
    assert "<script" not in page and "<img" not in page and "](javascript:" not in page
    assert "](<https://example.org/a_%28b%29>)" in row  # the one link, to the entry's own url
    assert json.loads(path.read_text())["method"] == text  # kept as given, escaped when shown


@pytest.mark.parametrize("field, text", REFUSED)
def test_a_hostile_string_is_refused_in_one_line(board, field, text):
    root, reports = board
    kw = {"method": "M", "url": "", "config": "", field: text}
    r = CliRunner().invoke(cli, ["leaderboard", "add", str(reports["oracle"]),
                            "--predictions", str(_p(reports["oracle"])), "--method", kw["method"],
                                 "--url", kw["url"], "--config", kw["config"], "--root", str(root)])
    lines = [x for x in r.output.splitlines() if x.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and field in lines[0] and len(lines[0]) < 300, r.output
    assert lb.load_entries(root) == []


def test_check_refuses_a_committed_entry_with_a_hostile_url(board):
    root, reports = board
    path = lb.add(reports["oracle"], predictions_path=_p(reports["oracle"]), method="M", root=root)
    entry = json.loads(path.read_text())
    entry["url"] = "javascript:alert(document.cookie)"
    entry["entry_sha256"] = lb._digest(entry)  # consistent on its face
    path.write_text(json.dumps(entry))
    problems = lb.check(root)
    assert len(problems) == 1 and "url must be an https:// or http://" in problems[0]


def test_check_refuses_a_boolean_passed_off_as_seed_0(board):
    """false == 0 in Python: an entry (a stranger's JSON) whose seed is false is not seed 0."""
    root, reports = board
    path = lb.add(reports["oracle"], predictions_path=_p(reports["oracle"]), method="M", root=root)
    entry = json.loads(path.read_text())
    entry["seed"] = False
    entry["entry_sha256"] = lb._digest(entry)  # consistent on its face
    path.write_text(json.dumps(entry))
    problems = lb.check(root)
    assert len(problems) == 1 and "not scored on the official part/test" in problems[0]


def test_grasp_figures_with_a_number_of_another_type_are_not_the_official_protocol():
    from graspme_bench.grasp.evaluate import OFFICIAL, REPORT_VERSION
    from graspme_bench.grasp.official import FIGURES, grasps_problems, official_settings

    s = official_settings()

    def entry(settings, scenes=OFFICIAL["scenes"]):
        return {"predictions_sha256": "p", "dataset_sha256": "d",
                "grasps": {"grasp_eval_version": REPORT_VERSION, "settings": settings, "scenes": scenes,
                           "predictions_sha256": "p", "annotations_sha256": "d",
                           "figures": dict.fromkeys(FIGURES)}}
    assert grasps_problems(entry(s)) == []
    for bad in ({**s, "seed": False}, {**s, "grasps_per_object": 2.0},
                {**s, "class_agnostic": 1}):
        assert bad == s  # what Python's == lets through
        assert grasps_problems(entry(bad)) == ["its grasp figures were not made with the official protocol"]
    not_official = ["its grasp figures were not made with the official protocol"]
    assert grasps_problems(entry(s, scenes=100.0)) == not_official


def test_an_entry_keeps_its_predictions_and_check_verifies_them(board, tmp_path):
    """`leaderboard add --predictions PREDS` keeps the exact bytes scored, gzip-compressed, named
    by their SHA-256 (the same bytes every time); check refuses an entry whose file is missing,
    not gzip or other bytes; add refuses no file, or a file the report did not score."""
    import gzip

    from graspme_bench.kept_predictions import compress, kept_path

    root, reports = board
    runner = CliRunner()
    preds = _p(reports["random"])
    r = runner.invoke(cli, ["leaderboard", "add", str(reports["random"]), "--method", "R",
                            "--root", str(root)])
    assert r.exit_code == 2 and "--predictions" in r.output and len(r.output.strip().splitlines()) == 1
    r = runner.invoke(cli, ["leaderboard", "add", str(reports["random"]),
                            "--predictions", str(_p(reports["oracle"])),
                            "--method", "R", "--root", str(root)])
    assert r.exit_code == 2 and "not the predictions file the report scored" in r.output
    assert not list((root / "entries").glob("*")) and not (root / "predictions").exists()
    r = runner.invoke(cli, ["leaderboard", "add", str(reports["random"]), "--predictions", str(preds),
                            "--method", "R", "--root", str(root)])
    assert r.exit_code == 0, r.output
    (path, entry), = lb.load_entries(root)
    kept = kept_path(root, entry["predictions_sha256"])
    assert kept.name == hashlib.sha256(preds.read_bytes()).hexdigest() + ".json.gz"
    assert gzip.decompress(kept.read_bytes()) == preds.read_bytes()
    assert kept.read_bytes() == compress(preds.read_bytes())  # deterministic
    assert lb.check(root) == []
    good = kept.read_bytes()
    for damage, words in ((b"", "not a readable gzip"), (b"not gzip at all", "not a readable gzip"),
                          (compress(preds.read_bytes() + b" "), "other bytes than the ones scored"),
                          (None, "are not kept")):
        if damage is None:
            kept.unlink()
        else:
            kept.write_bytes(damage)
        problems = lb.check(root)
        assert len(problems) == 1 and path.name in problems[0] and words in problems[0], problems
        kept.write_bytes(good)
    assert lb.check(root) == []


def test_rescore_scores_every_entry_again_from_its_kept_predictions(board, part_root, part_ds, tmp_path):
    """An entry scored under an earlier metric (here: made to look so, its figures stale) is
    refused by check; `leaderboard rescore DATA` scores its kept predictions under the present
    metric, makes its floor again (random keypoints, seed 0, in its boxes), rewrites it and check
    passes; an entry already current is left byte for byte; a baseline entry is made again."""
    root, reports = board
    data = part_root.parent / "rescore-data"
    if not data.exists():
        data.mkdir()
        (data / "part").symlink_to(part_root, target_is_directory=True)
    from graspme_bench.io import dumps
    from tests.test_score import _noisy

    noisy = tmp_path / "noisy.json"
    noisy.write_text(json.dumps(_noisy(part_ds, seed=2)))
    floor_preds = tmp_path / "floor.json"
    # as `baseline run` writes
    floor_preds.write_bytes(dumps(registry.run(random_baseline, part_ds, {"seed": 0, "boxes": noisy})))
    rep, floor = (tmp_path / "noisy-report.json", tmp_path / "floor-report.json")
    for src, out in ((noisy, rep), (floor_preds, floor)):
        out.write_text(json.dumps(score_file(src, data=part_ds, log=lambda m: None)))
    path = lb.add(rep, "Noisy", root=root, floor_path=floor, predictions_path=noisy)
    current = lb.add(reports["oracle"], "Oracle", root=root, predictions_path=_p(reports["oracle"]))
    fresh = json.loads(path.read_text())
    stale = json.loads(path.read_text())
    stale["metric_version"] = stale["report"]["metric_version"] = "1.3"
    stale["report"]["metrics"]["AP_manifold"] += 7.0
    stale["floor"]["metrics"]["IoU_clip"] += 3.0
    stale["entry_sha256"] = lb._digest(stale)
    path.write_text(json.dumps(stale))
    before = current.read_bytes()
    assert any("metric version 1.3" in p for p in lb.check(root))
    r = CliRunner().invoke(cli, ["leaderboard", "rescore", str(data), "--root", str(root), "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert "1 entries rewritten" in r.output and "part-test-oracle.json: unchanged" in r.output
    again = json.loads(path.read_text())
    assert again["metric_version"] == lb.METRIC_VERSION
    for part in ("metrics", "ranking", "per_category"):
        assert again["report"][part] == fresh["report"][part], part
    assert again["floor"] == fresh["floor"] and again["date"] == fresh["date"]
    assert current.read_bytes() == before
    assert lb.check(root) == []
    assert lb.check(root, data) == []  # --rescore re-scores the kept predictions too
    # the kept file gone: rescore says which entry, in one line
    from graspme_bench.kept_predictions import kept_path

    kept_path(root, again["predictions_sha256"]).unlink()
    r = CliRunner().invoke(cli, ["leaderboard", "rescore", str(data), "--root", str(root)])
    assert r.exit_code == 2 and path.name in r.output and "not kept" in r.output
