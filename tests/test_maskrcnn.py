"""The Mask R-CNN baseline: training, resuming, determinism and predictions on a tiny split
(skipped without torch)."""

import json

import pytest

from graspme_bench.baselines.maskrcnn.config import get_config

torch = pytest.importorskip("torch", reason="torch is not installed (pip install 'graspme-bench[baseline]')")
pytest.importorskip("torchvision")


def _tiny(iterations, **kw):
    over = {"iterations": iterations, "image_size": 128, "batch_size": 2, "checkpoint_every": 2, **kw}
    return get_config("R50-P-M-40").with_overrides(**over)


def _weights(path):
    return torch.load(path, weights_only=True)["model"]


def _equal(a, b):
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_two_iterations_write_the_final_model(tmp_path, part_root):
    from graspme_bench.baselines.maskrcnn.train import train

    final = train(_tiny(2), part_root / "test", tmp_path / "run", log=lambda m: None)
    assert final.name == "model_final.pt"
    meta = json.loads((tmp_path / "run" / "model_final.json").read_text())
    assert meta["config"]["iterations"] == 2 and len(meta["data_sha256"]) == 64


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
    train(_tiny(30, checkpoint_every=100), part_root / "test", tmp_path / "run", log=lambda m: None,
          history=losses)
    assert len(losses) == 30
    assert sum(losses[-5:]) / 5 < 0.8 * sum(losses[:5]) / 5


def test_predictions_pass_validation_and_score(tmp_path, part_root):
    from click.testing import CliRunner

    from graspme_bench.baselines.maskrcnn.train import train
    from graspme_bench.cli import cli

    final = train(_tiny(2), part_root / "test", tmp_path / "run", log=lambda m: None)
    preds = tmp_path / "preds.json"
    r = CliRunner().invoke(cli, ["baseline", "run", "maskrcnn", "--data", str(part_root), "--subset",
                                 "test", "--checkpoint", str(final), "-o", str(preds)])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(cli, ["score", str(preds), "--data", str(part_root / "test"), "--class-agnostic"])
    assert r.exit_code == 0, r.output
