"""The plugin registry and the baseline / score commands end to end."""

import json
import subprocess
import sys
from importlib.metadata import EntryPoint

import pytest

from graspme_bench.baselines import registry
from graspme_bench.errors import GraspmeError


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
    assert rep["metrics"]["AP_kp"] == 100 and rep["metric_version"] == "1.1"
    assert rep["dataset"]["split"] == "part" and rep["dataset"]["split_spec_sha256"]
