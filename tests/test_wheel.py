"""The package as a user installs it from a wheel, outside the checkout (issue 44): the shipped
leaderboard and official digests travel with it, `leaderboard check` reads them, and a command
that would write into site-packages says so instead."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    pytest.importorskip("hatchling", reason="hatchling is not installed (the test extra has it)")
    tmp = tmp_path_factory.mktemp("wheel")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                        "-w", str(tmp / "dist"), str(ROOT)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    wheel, = (tmp / "dist").glob("graspme_bench-*.whl")
    site = tmp / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site),
                        str(wheel)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    work = tmp / "elsewhere"  # a folder with no leaderboard/ in it
    work.mkdir()
    return site, work


def _run(site, cwd, *args):
    env = {**os.environ, "PYTHONPATH": str(site)}  # before the checkout's editable install
    return subprocess.run([sys.executable, "-m", "graspme_bench", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_the_wheel_checks_the_board_it_ships(installed):
    site, work = installed
    shipped = site / "graspme_bench" / "_data" / "leaderboard"
    assert (shipped / "official.json").is_file()
    n = len(list((shipped / "entries").glob("*.json"))) + len(list((shipped / "planners").glob("*.json")))
    here = ROOT / "leaderboard"
    mine = len(list((here / "entries").glob("*.json"))) + len(list((here / "planners").glob("*.json")))
    assert n == mine > 0
    r = subprocess.run([sys.executable, "-c", "import graspme_bench; print(graspme_bench.__file__)"],
                       cwd=work, env={**os.environ, "PYTHONPATH": str(site)}, capture_output=True, text=True)
    assert r.stdout.strip().startswith(str(site))  # the wheel's package, not the checkout's
    r = _run(site, work, "leaderboard", "check")
    assert r.returncode == 0 and f"{n} entries, all valid" in r.stdout, r.stdout + r.stderr


def test_from_a_wheel_a_writing_command_needs_a_folder_to_write_to(installed, tmp_path):
    site, work = installed
    r = _run(site, work, "leaderboard", "render")
    lines = [x for x in (r.stdout + r.stderr).splitlines() if x.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "read only" in lines[0], r.stdout + r.stderr
    shipped = site / "graspme_bench" / "_data" / "leaderboard" / "README.md"
    assert shipped.read_bytes() == (ROOT / "leaderboard" / "README.md").read_bytes()  # not written
    board = tmp_path / "board"
    (board / "entries").mkdir(parents=True)
    r = _run(site, work, "leaderboard", "render", "--root", str(board))
    assert r.returncode == 0 and (board / "README.md").is_file(), r.stderr
    # a clone of the board in the current folder is the default root
    r = _run(site, tmp_path, "leaderboard", "check")
    assert r.returncode == 0, r.stdout + r.stderr  # tmp_path/leaderboard is not there: the shipped one
    (tmp_path / "leaderboard").symlink_to(board, target_is_directory=True)
    r = _run(site, tmp_path, "leaderboard", "check")
    assert r.returncode == 0 and "0 entries, all valid" in r.stdout
    assert json.loads((site / "graspme_bench" / "_data" / "leaderboard" / "official.json").read_text())


def test_the_readme_tour_runs_from_the_wheel(installed, tmp_path):
    """generate, verify, baseline run, score and leaderboard add/check/render/site, from the installed
    wheel in a folder outside the checkout, with the board in ./leaderboard (a submitter's fork)."""
    site, _ = installed
    work = tmp_path / "fork"
    (work / "leaderboard" / "entries").mkdir(parents=True)
    steps = [
        ("generate", "--split", "simple", "--subset", "test", "--scenes", "2", "--image-size", "64",
         "--workers", "1", "--out", "data/simple", "--quiet"),
        ("verify", "data/simple", "--sample", "1"),
        ("baseline", "run", "oracle", "--data", "data/simple", "--subset", "test", "-o", "preds.json"),
        ("score", "preds.json", "--data", "data/simple/test", "--json", "report.json"),
    ]
    for args in steps:
        r = _run(site, work, *args)
        assert r.returncode == 0, (args, r.stdout[-1000:], r.stderr[-1000:])
    report = json.loads((work / "report.json").read_text())
    assert report["ranking"]["AP_manifold_class_agnostic"] == 100.0
    # the docs the help texts and errors name are in the wheel
    r = _run(site, work, "docs", "metrics")
    assert r.returncode == 0 and r.stdout.startswith("# Metrics")
    assert "What changed in metric version" in r.stdout
    r = _run(site, work, "docs")
    assert r.returncode == 0 and "grasping" in r.stdout and "training" in r.stdout
    # not the official ground truth (2 scenes at 64 px): refused in one line, nothing written
    r = _run(site, work, "leaderboard", "add", "report.json", "--predictions", "preds.json",
             "--method", "Mine")
    assert r.returncode == 2 and "not scored on the official simple/test" in r.stderr
    assert list((work / "leaderboard" / "entries").iterdir()) == []
    r = _run(site, work, "leaderboard", "render")
    assert r.returncode == 0 and (work / "leaderboard" / "README.md").is_file()
    r = _run(site, work, "leaderboard", "site", "site", "--data", "data", "--images", "1")
    assert r.returncode == 0 and (work / "site" / "index.html").is_file(), r.stderr[-1000:]
    assert (work / "site" / "site.js").is_file() and (work / "site" / "submit.html").is_file()
