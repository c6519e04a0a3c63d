"""--renderer egl: works here with labels close to TinyRenderer's, or refuses in one line."""

import subprocess
import sys

import pytest

from graspme_bench.errors import GraspmeError


def _egl_or_skip():
    from graspme_bench.generate.worker import _simulator

    try:
        _simulator("egl")  # the process's one EGL client, kept for the tests below
    except GraspmeError as e:
        assert "EGL renderer is not available" in str(e)
        pytest.skip(f"no EGL here: {e}")


def test_egl_dataset_is_recorded_verified_and_never_official(tmp_path):
    _egl_or_skip()
    from graspme_bench.generate import Request, generate
    from graspme_bench.generate.verify import verify

    out = tmp_path / "egl"
    generate(Request(split="part", seed=0, subsets=("test",), scenes=2, workers=1, out=out,
                     image_size=128, renderer="egl"), progress=False, log=lambda m: None)
    import json

    assert json.loads((out / "dataset.json").read_text())["renderer"] == "egl"
    rep = verify(out, sample=1)
    assert rep.ok, rep.problems
    assert any("not an official split" in line for line in rep.lines)


def test_egl_labels_are_close_to_tinyrenderer():
    _egl_or_skip()
    from pycocotools import mask as mask_utils

    from graspme_bench.generate import run_shard

    tiny, _ = run_shard("part", 0, "val", [3], None, 256, "tiny")
    egl, _ = run_shard("part", 0, "val", [3], None, 256, "egl")
    by_id = {a["segmentation_id"]: a for a in egl[0]["annotations"]}
    for a in tiny[0]["annotations"]:
        b = by_id[a["segmentation_id"]]
        assert mask_utils.iou([a["segmentation"]], [b["segmentation"]], [0])[0, 0] > 0.8


def test_unknown_renderer_is_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "graspme_bench", "generate", "--split", "part",
                        "--renderer", "vulkan", "--out", str(tmp_path / "x")], capture_output=True, text=True)
    assert r.returncode == 2 and "vulkan" in r.stderr and r.stderr.strip().count("\n") == 0


def test_quiet_egl_runs_print_only_their_last_line(tmp_path):
    """--quiet with --renderer egl: nothing of the EGL plugin's (its GL vendor line, printed with
    its first images, and its goodbye) reaches the terminal, with one worker or two."""
    _egl_or_skip()
    for workers in (1, 2):
        argv = ["generate", "--split", "simple", "--subset", "test", "--scenes", "2", "--image-size", "64",
                "--workers", str(workers), "--renderer", "egl", "--quiet", "--out",
                str(tmp_path / f"w{workers}")]
        r = subprocess.run([sys.executable, "-m", "graspme_bench", *argv], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        out = [x for x in (r.stdout + r.stderr).splitlines() if x.strip()]
        assert out == [f"simple/test: 2 scenes in {tmp_path / f'w{workers}' / 'test'}"], out
