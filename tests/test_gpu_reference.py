"""benchmarks/gpu_reference.py end to end on a CPU at tiny sizes: scenes, a speed probe, training
for the time left, inference, score, and a leaderboard entry with its timings (skipped without
torch). The GPU run itself is the same script with its defaults."""

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytest.importorskip("torch", reason="torch is not installed (pip install 'graspme-bench[baseline]')")


def test_the_gpu_script_runs_end_to_end_on_a_cpu(tmp_path):
    from graspme_bench import leaderboard as lb
    from graspme_bench.score.api import score_file

    out, data = tmp_path / "out", tmp_path / "data"
    argv = [sys.executable, str(ROOT / "benchmarks" / "gpu_reference.py"), "--device", "cpu",
            "--minutes", "1.5",
            "--train-scenes", "3", "--test-scenes", "2", "--image-size", "64", "--batch-size", "2",
            "--roi-samples", "16", "--keypoint-head", "1x32", "--workers", "1", "--data", str(data),
            "--out", str(out)]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    entry = json.loads((out / "entry.json").read_text())
    timings = json.loads((out / "timings.json").read_text())
    assert entry["timings"] == timings and timings["iterations"] >= 1
    for k in ("scenes_per_s", "iterations_per_s", "images_per_s", "generate_s", "train_s", "inference_s"):
        assert timings[k] > 0, k
    assert timings["scenes"] == 5 and f"{timings['iterations']} iterations" in entry["config"]
    test = data / "part-64px" / "test"
    official = {"part/test": hashlib.sha256((test / "annotations.json").read_bytes()).hexdigest()}
    assert lb.check_entry(entry, official) == []  # a valid entry, on the data it was scored on
    assert entry["report"]["dataset"]["images"] == 2 and entry["report"]["class_agnostic"] is True
    again = score_file(out / "predictions.json", data=test, class_agnostic=True, log=lambda m: None)
    assert again["metrics"] == entry["report"]["metrics"]  # the entry scores the predictions it kept
    final = json.loads((out / "run" / "model_final.json").read_text())
    assert final["config"]["iterations"] == timings["iterations"] and final["amp"] is False
