"""The Mask R-CNN baseline: training, resuming, determinism and predictions on a tiny split
(skipped without torch)."""

import json

import pytest

from graspme_bench.baselines.maskrcnn.config import get_config

torch = pytest.importorskip("torch", reason="torch is not installed (pip install 'graspme-bench[baseline]')")
pytest.importorskip("torchvision")


def _tiny(iterations, **kw):
    # 32 ROI samples per image (not 128): the mask and keypoint heads, most of a CPU iteration,
    # run on a quarter of them.
    over = {"iterations": iterations, "image_size": 128, "batch_size": 2, "checkpoint_every": 2,
            "box_batch_size_per_image": 32, **kw}
    return get_config("R50-P-M-40").with_overrides(**over)


def _weights(path):
    return torch.load(path, weights_only=True)["model"]


def _equal(a, b):
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def two_iterations(tmp_path_factory, part_root):
    from graspme_bench.baselines.maskrcnn.train import train

    run = tmp_path_factory.mktemp("maskrcnn") / "run"
    return train(_tiny(2), part_root / "test", run, log=lambda m: None)


def test_two_iterations_write_the_final_model(two_iterations):
    final = two_iterations
    assert final.name == "model_final.pt" and final.is_file()
    meta = json.loads((final.parent / "model_final.json").read_text())
    assert meta["config"]["iterations"] == 2 and len(meta["data_sha256"]) == 64
    ck = torch.load(final, weights_only=True)
    assert ck["num_keypoints"] == 10 and ck["num_classes"] == 2


def test_resume_gives_the_weights_of_an_uninterrupted_run(tmp_path, part_root):
    from graspme_bench.baselines.maskrcnn.train import train

    whole = train(_tiny(4), part_root / "test", tmp_path / "a", log=lambda m: None)
    train(_tiny(4), part_root / "test", tmp_path / "b", log=lambda m: None, stop_after=2)  # killed at 2
    assert not (tmp_path / "b" / "model_final.pt").exists()
    logs = []
    resumed = train(_tiny(4), part_root / "test", tmp_path / "b", log=logs.append)
    assert any("resuming" in m for m in logs)
    assert _equal(_weights(whole), _weights(resumed))
    again = train(_tiny(4), part_root / "test", tmp_path / "c", log=lambda m: None)  # the same command
    assert _equal(_weights(whole), _weights(again))


def test_thirty_iterations_lower_the_loss(tmp_path, part_root):
    from graspme_bench.baselines.maskrcnn.train import train

    losses = []
    train(_tiny(30, checkpoint_every=100, lr=0.01, warmup_iterations=5), part_root / "test",
          tmp_path / "run", log=lambda m: None, history=losses)
    assert len(losses) == 30
    # each loss is of another random batch and augmentation: compare means of five
    assert sum(losses[-5:]) / 5 < 0.85 * sum(losses[:5]) / 5


def test_predictions_pass_validation_and_score(tmp_path, part_root, two_iterations):
    from click.testing import CliRunner

    from graspme_bench.cli import cli

    preds = tmp_path / "preds.json"
    r = CliRunner().invoke(cli, ["baseline", "run", "maskrcnn", "--data", str(part_root), "--subset",
                                 "test", "--checkpoint", str(two_iterations), "-o", str(preds),
                                 "--max-detections", "20"])
    assert r.exit_code == 0, r.output
    records = json.loads(preds.read_text())
    per_image = {}
    for p in records:
        per_image[p["image_id"]] = per_image.get(p["image_id"], 0) + 1
        assert len(p["keypoints"]) == 30 and set(p["segmentation"]) == {"size", "counts"}
    assert max(per_image.values(), default=0) <= 20
    r = CliRunner().invoke(cli, ["score", str(preds), "--data", str(part_root / "test"), "--class-agnostic"])
    assert r.exit_code == 0, r.output


def test_a_file_that_is_not_a_checkpoint_gets_one_line(tmp_path, part_root):
    """Random bytes, a JSON file, and a torch file holding something else: one line, exit 2."""
    import subprocess
    import sys

    import torch

    junk = tmp_path / "junk.pt"
    junk.write_bytes(bytes(range(256)) * 8)
    as_json = tmp_path / "preds.pt"
    as_json.write_text("[]")
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, other)
    for f in (junk, as_json, other):
        argv = ["baseline", "run", "maskrcnn", "--checkpoint", str(f), "--data", str(part_root),
                "--subset", "test", "-o", str(tmp_path / "p.json")]
        r = subprocess.run([sys.executable, "-m", "graspme_bench", *argv], capture_output=True, text=True,
                           timeout=300)
        lines = [x for x in r.stderr.splitlines() if x.strip()]
        assert r.returncode == 2 and "Traceback" not in r.stderr, (f, r.stderr)
        assert len(lines) == 1 and str(f) in lines[0], (f, r.stderr)
    assert not (tmp_path / "p.json").exists()
