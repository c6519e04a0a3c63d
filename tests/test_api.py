"""The Python API at the package root: a full round trip, records scored in memory as a file
would be, and an import that stays light."""

import json
import subprocess
import sys

import pytest

import graspme_bench as gb


def test_round_trip_in_python(tmp_path):
    root = gb.generate_split("part", subsets=("test",), scenes=3, out=tmp_path / "part", image_size=64,
                             workers=1)
    sdir = gb.open_subset(root, "test")
    assert sdir == root / "test" and gb.open_subset(sdir) == sdir
    preds = gb.baselines.get("oracle").predict(sdir, {})
    in_memory = gb.score_predictions(preds, data=root, subset="test")
    assert in_memory["metrics"]["AP_kp"] == pytest.approx(100.0)
    path = tmp_path / "preds.json"
    path.write_text(json.dumps(preds, separators=(",", ":")))
    from_file = gb.score_predictions(path, data=sdir)
    assert from_file["metrics"] == in_memory["metrics"]
    assert from_file["predictions"]["sha256"] == in_memory["predictions"]["sha256"]  # same bytes
    strict = gb.score_predictions(path, data=sdir, score_min=1.0)["operating_point"]
    assert strict["score_min"] == 1.0 and strict["detections"] == sum(p["score"] >= 1.0 for p in preds)
    assert gb.verify_dataset(root, sample=1).ok
    assert "part" in gb.split_names() and gb.get_split("part").num_keypoints == 10
    assert "mug" in gb.load_catalog()


def test_bad_records_in_memory_are_refused_like_a_file(part_ds):
    with pytest.raises(gb.PredictionsError, match="prediction 0: missing field 'score'"):
        gb.score_predictions([{"image_id": 2000000, "category_id": 1}], data=part_ds)
    with pytest.raises(gb.GraspmeError, match="not plain JSON"):
        gb.score_predictions([{"image_id": 2000000, "category_id": 1, "score": float("nan"),
                               "bbox": [0, 0, 1, 1]}], data=part_ds)


def test_every_public_name_resolves_and_import_stays_light():
    for name in gb.__all__:
        assert getattr(gb, name) is not None, name
    code = "import sys, graspme_bench; print('pybullet' in sys.modules, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


@pytest.mark.parametrize("how", ["script", "stdin"])
def test_the_api_works_from_a_plain_script_and_from_stdin(tmp_path, how):
    """docs/API.md's generate, saved as a script with no `if __name__ == "__main__":` (or piped
    to `python -`): the workers must not run the user's program again (before, each worker
    started its own generate and the run failed after 3 retries)."""
    import subprocess
    import sys

    code = ("import graspme_bench as gb\n"
            "root = gb.generate_split('part', seed=0, subsets=('val',), scenes=4, out='data/part',\n"
            "                         workers=2, image_size=64)\n"
            "print('done', sorted(p.name for p in (root / 'val' / 'images').iterdir()))\n")
    script = tmp_path / "plain.py"
    script.write_text(code)
    args = [sys.executable, str(script)] if how == "script" else [sys.executable, "-"]
    r = subprocess.run(args, cwd=tmp_path, input=None if how == "script" else code, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "done ['000000.png', '000001.png', '000002.png', '000003.png']" in r.stdout
    assert "Traceback" not in r.stderr
