"""The plugin registry and the baseline / score commands end to end."""

import json
import os
import shutil
import subprocess
import sys
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest

from graspme_bench.baselines import registry
from graspme_bench.errors import GraspmeError
from graspme_bench.score.report import METRIC_VERSION


def test_builtin_baselines_are_registered():
    assert {"oracle", "random"} <= set(registry.known())
    assert registry.get("oracle").name == "oracle"


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(GraspmeError, match="unknown baseline 'nope'; known: .*oracle.*random"):
        registry.get("nope")


def test_module_attribute_names_a_plugin():
    assert registry.get("graspme_bench.baselines.oracle:plugin").name == "oracle"
    with pytest.raises(GraspmeError, match="cannot load baseline"):
        registry.get("graspme_bench.baselines.oracle:missing")


def test_duplicate_names_are_refused(monkeypatch):
    eps = [EntryPoint("dup", "a.b:c", registry.GROUP), EntryPoint("dup", "d.e:f", registry.GROUP)]
    monkeypatch.setattr(registry, "entry_points", lambda group: eps)
    with pytest.raises(GraspmeError, match="two baselines are named 'dup'"):
        registry.known()


def test_plugins_are_loaded_only_when_named(monkeypatch):
    loaded = []

    class Lazy(EntryPoint):
        def load(self):
            loaded.append(self.name)
            return super().load()

    eps = [Lazy("oracle", "graspme_bench.baselines.oracle:plugin", registry.GROUP),
           Lazy("broken", "no_such_module:plugin", registry.GROUP)]
    monkeypatch.setattr(registry, "entry_points", lambda group: eps)
    assert registry.get("oracle").name == "oracle" and loaded == ["oracle"]
    with pytest.raises(ModuleNotFoundError):  # a plugin's own error is raised, not hidden
        registry.get("broken")


def test_cli_baseline_then_score(tmp_path, part_root):
    preds = tmp_path / "oracle.json"
    run = [sys.executable, "-m", "graspme_bench"]
    subprocess.run([*run, "baseline", "run", "oracle", "--data", str(part_root), "--subset", "test",
                    "-o", str(preds)], check=True, capture_output=True)
    report = tmp_path / "report.json"
    r = subprocess.run([*run, "score", str(preds), "--data", str(part_root / "test"), "--json",
                        str(report), "--per-category"], check=True, capture_output=True, text=True)
    assert "100.0" in r.stdout and "per category" in r.stdout
    rep = json.loads(report.read_text())
    assert rep["metrics"]["AP_kp"] == 100 and rep["metric_version"] == METRIC_VERSION
    assert rep["dataset"]["split"] == "part" and rep["dataset"]["split_spec_sha256"]


PLUGIN_PKG = Path(__file__).parent / "fixtures" / "plugin_pkg"


def test_a_third_party_plugin_installed_with_pip_declares_and_takes_an_option(tmp_path, part_root):
    """docs/PLUGINS.md's example, installed from its folder with pip (entry point and all), then
    listed, helped and run through the CLI and the Python API with its one option."""
    src, site = tmp_path / "src", tmp_path / "site"
    shutil.copytree(PLUGIN_PKG, src)
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-build-isolation", "--no-deps",
                    "--no-index", "--target", str(site), str(src)], check=True, capture_output=True)
    env = {**os.environ, "PYTHONPATH": str(site)}
    run = [sys.executable, "-m", "graspme_bench"]

    def cli(*args):
        return subprocess.run([*run, *args], env=env, capture_output=True, text=True)

    r = cli("baseline", "list")
    assert "diagonal" in r.stdout and "--margin FLOAT (default 0.1)" in r.stdout, r.stdout
    r = cli("baseline", "run", "diagonal", "--help")
    assert "--margin" in r.stdout and "0.0<=x<=0.5" in r.stdout and "Examples:" in r.stdout
    firsts = {}
    for margin in ("0.1", "0.3"):
        out = tmp_path / f"diag-{margin}.json"
        r = cli("baseline", "run", "diagonal", "--data", str(part_root), "--subset", "test",
                "-o", str(out), "--margin", margin)
        assert r.returncode == 0, r.stderr
        p = json.loads(out.read_text())[0]
        x, _, w, _ = p["bbox"]
        firsts[margin] = (p["keypoints"][0] - x) / w
    assert firsts == pytest.approx({"0.1": 0.1, "0.3": 0.3})  # the option reached the plugin
    r = cli("baseline", "run", "diagonal", "--data", str(part_root), "--subset", "test",
            "-o", str(tmp_path / "x.json"), "--margin", "0.9")
    assert r.returncode == 2 and "0.0<=x<=0.5" in r.stderr and "Traceback" not in r.stderr
    code = ("import graspme_bench as gb, sys\n"
            "sub = gb.open_subset(sys.argv[1], 'test')\n"
            "print(len(gb.baselines.run('diagonal', sub, {'margin': 0.2})))\n"
            "try:\n    gb.baselines.run('diagonal', sub, {'margn': 0.2})\n"
            "except gb.GraspmeError as e:\n    print(e)\n")
    r = subprocess.run([sys.executable, "-c", code, str(part_root)], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    n, message = r.stdout.splitlines()
    assert int(n) > 0 and "did you mean 'margin'" in message
    # its per-image hook, in clutter's worker processes (which import the plugin themselves)
    report = tmp_path / "clutter.json"
    r = cli("clutter", "diagonal", "--data", str(part_root), "--subset", "test", "--scenes", "2",
            "--workers", "2", "--margin", "0.3", "--quiet", "--json", str(report))
    assert r.returncode == 0, r.stderr
    rep = json.loads(report.read_text())
    assert rep["plugin"]["options"] == {"margin": 0.3} and rep["overall"]["attempts"] > 0


def test_the_plugin_docs_show_the_example_the_suite_installs():
    doc = (Path(__file__).parent.parent / "docs" / "PLUGINS.md").read_text()
    block = doc.split("```python\n# graspme_diagonal/plugin.py\n", 1)[1].split("```", 1)[0]
    assert block == (PLUGIN_PKG / "graspme_diagonal" / "plugin.py").read_text()


def test_declared_options_are_checked_and_defaulted():
    from graspme_bench.baselines.options import Option, resolve
    from graspme_bench.errors import OptionError

    decl = (Option("seed", int, 0, "s"), Option("boxes", Path, help="b"), Option("fast", bool, False, "f"),
            Option("mode", str, "a", "m", choices=("a", "b")), Option("need", float, required=True, min=0))
    assert resolve(decl, {"need": 1}, "x") == {"seed": 0, "boxes": None, "fast": False, "mode": "a",
                                               "need": 1.0}
    assert resolve(decl, {"need": "2.5", "seed": "3", "boxes": "p.json"}, "x")["boxes"] == Path("p.json")
    for given, message in [({}, "needs the option need"), ({"need": -1}, "must lie in"),
                           ({"need": 1, "seed": 1.5}, "takes int"),
                           ({"need": 1, "fast": "yes"}, "takes bool"),
                           ({"need": 1, "mode": "c"}, "is one of a, b"),
                           ({"need": 1, "sed": 1}, "no option 'sed' \\(did you mean 'seed'\\?\\)")]:
        with pytest.raises(OptionError, match=message):
            resolve(decl, given, "x")


def test_maskrcnn_declares_its_options_once():
    from graspme_bench.baselines.maskrcnn.plugin import plugin

    names = [o.name for o in registry.run_options(plugin)]
    assert names == ["checkpoint", "device", "batch_size", "max_detections", "score_min", "proposals",
                     "norm_stats"]
    norm = next(o for o in registry.run_options(plugin) if o.name == "norm_stats")
    assert norm.default == "auto" and norm.choices == ("auto", "running", "image")
    assert registry.trains(plugin) and "config" in [o.name for o in registry.train_options(plugin)]
    assert not registry.trains(registry.get("oracle"))
    with pytest.raises(GraspmeError, match="does not train; these do: maskrcnn"):
        registry.train("oracle", ".", {})
    with pytest.raises(GraspmeError, match="needs the option checkpoint"):
        registry.run("maskrcnn", ".", {})
