"""Same (split, seed, subset, index), same bytes: across worker counts, order, processes,
interruptions and extensions. Plus the refusals of generate."""

import json
import os
import subprocess
import sys

import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from graspme_bench.cli import cli
from graspme_bench.errors import GraspmeError
from graspme_bench.generate import Request, dataset_lock, generate, run_shard
from graspme_bench.specs.registry import SPLITS, scene_rng
from tests.helpers import tree_digest

QUIET = {"progress": False, "log": lambda m: None}


def _req(out, **kw):
    base = dict(split="part", seed=0, subsets=("test",), scenes=7, workers=1, out=out,
                image_size=128, shard_size=3)
    base.update(kw)
    return Request(**base)


def test_two_workers_give_the_same_bytes(part_root, tmp_path):
    generate(_req(tmp_path / "w2", workers=2), **QUIET)
    assert tree_digest(tmp_path / "w2") == tree_digest(part_root)


def test_a_scene_alone_or_out_of_order_is_the_same(part_ds, tmp_path):
    alone, _ = run_shard("part", 0, "test", [5], str(tmp_path), 128)
    batch, _ = run_shard("part", 0, "test", [6, 5, 3], str(tmp_path / "b"), 128)
    assert json.dumps(alone[0]) == json.dumps(batch[1])
    for rel in ("images/000005.png", "depth/000005.png", "segmentation/000005.png"):
        assert (tmp_path / rel).read_bytes() == (part_ds / rel).read_bytes()
        assert (tmp_path / "b" / rel).read_bytes() == (part_ds / rel).read_bytes()


def test_fresh_processes_give_the_same_bytes(tmp_path):
    outs = []
    for name in ("a", "b"):
        out = tmp_path / name
        subprocess.run([sys.executable, "-m", "graspme_bench", "generate", "--split", "simple",
                        "--subset", "val", "--scenes", "2", "--workers", "1", "--image-size", "96",
                        "--quiet", "--out", str(out)], check=True, capture_output=True)
        outs.append(tree_digest(out))
    assert outs[0] == outs[1] and len(outs[0]) > 6


def test_interrupted_run_resumes_to_the_same_bytes(part_root, tmp_path):
    out = tmp_path / "killed"
    calls = []

    def die_after_first_shard(records, timings):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        generate(_req(out), progress=False, log=lambda m: None, on_shard=die_after_first_shard)
    assert (out / "test" / ".shards").is_dir()  # the run really stopped half-way
    assert not (out / "test" / "annotations.json").exists()
    # every command that reads it names it incomplete and says how to complete it
    from graspme_bench.dataset.layout import open_dataset, open_subset
    from graspme_bench.errors import GraspmeError
    from graspme_bench.generate.verify import verify

    for read in (lambda: open_subset(out, "test"), lambda: open_subset(out / "test"),
                 lambda: open_dataset(out / "test")):
        said = r"incomplete subset: a generate was stopped after \d+ of its scenes; run the same `graspme"
        with pytest.raises(GraspmeError, match=said):
            read()
    problems = verify(out).problems
    assert problems and all("incomplete subset" in p for p in problems), problems
    (out / "test" / "images" / ".000006.png.123.tmp").write_bytes(b"half a file")  # as a kill leaves
    logs = []
    generate(_req(out), progress=False, log=logs.append)
    assert any("resuming" in m for m in logs)
    assert tree_digest(out) == tree_digest(part_root)  # no .shards, .lock or .tmp left either


def test_complete_dataset_is_left_alone(part_root):
    before = {p: p.stat().st_mtime_ns for p in part_root.rglob("*") if p.is_file()}
    logs = []
    generate(_req(part_root), progress=False, log=logs.append)
    assert any("nothing to do" in m for m in logs)
    assert before == {p: p.stat().st_mtime_ns for p in part_root.rglob("*") if p.is_file()}


def test_extending_a_subset_equals_making_it_at_once(part_root, tmp_path):
    out = tmp_path / "grow"
    generate(_req(out, scenes=4), **QUIET)
    generate(_req(out, scenes=7), **QUIET)
    assert tree_digest(out) == tree_digest(part_root)


@pytest.mark.parametrize("change", [{"seed": 1}, {"image_size": 96}, {"split": "simple"}])
def test_other_arguments_into_the_same_folder_are_refused(part_root, change):
    with pytest.raises(GraspmeError, match="choose another output folder"):
        generate(_req(part_root, **change), **QUIET)


def test_second_concurrent_run_is_refused(tmp_path):
    out = tmp_path / "busy"
    with dataset_lock(out):
        with pytest.raises(GraspmeError, match="another graspme-bench generate"):
            generate(_req(out, scenes=1), **QUIET)


@pytest.mark.parametrize("args, message", [
    (["--split", "medium"], "unknown split 'medium'"),
    (["--split", "part", "--seed", "-1"], "'--seed': -1 is not in the range x>=0"),
    (["--split", "part", "--scenes", "0"], "'--scenes': 0 is not in the range x>=1"),
    (["--split", "part", "--scenes", "many"], "'many' is not a valid integer"),
    (["--split", "unseen", "--subset", "train"], "has no subset 'train'"),
    (["--split", "part", "--scenes", "40001"], "more than the"),
    (["--split", "part", "--workers", "0"], "'--workers': 0 is not in the range 1<=x<=512"),
    (["--split", "part", "--subset", "test=0"], "must be a whole number >= 1"),
    (["--split", "part", "--subset", "test=some"], "must be a whole number >= 1"),
    (["--split", "unseen", "--subset", "train=3"], "has no subset 'train'"),
    (["--split", "part", "--subset", "val=2", "--subset", "val=3"], "given twice"),
    (["--split", "part", "--subset", "test=4001"], "more than the"),
])
def test_bad_arguments_give_one_line(args, message, tmp_path):
    r = subprocess.run([sys.executable, "-m", "graspme_bench", "generate", *args, "--out",
                        str(tmp_path / "x")], capture_output=True, text=True)
    assert r.returncode == 2
    assert message in r.stderr and r.stderr.strip().count("\n") == 0, r.stderr
    assert "Traceback" not in r.stderr


def test_unwritable_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    r = CliRunner().invoke(cli, ["generate", "--split", "part", "--scenes", "1", "--out",
                                 str(blocker / "sub")])
    assert r.exit_code == 2 and "cannot write" in r.output


def test_failed_write_leaves_nothing_under_a_final_name(tmp_path, monkeypatch):
    import errno

    import graspme_bench.io as gio

    real = os.replace

    def full_disk(src, dst):
        if str(dst).endswith("depth/000000.png"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(gio.os, "replace", full_disk)
    with pytest.raises(GraspmeError, match="No space left"):
        run_shard("part", 0, "test", [0], str(tmp_path), 64)  # in this process
    assert not (tmp_path / "depth" / "000000.png").exists()
    assert not list(tmp_path.rglob("*.tmp"))


def test_worker_errors_reach_the_user_as_one_line(tmp_path):
    import shutil

    out = tmp_path / "blocked"
    generate(_req(out, scenes=1), **QUIET)
    (out / "test" / "annotations.json").unlink()
    shutil.rmtree(out / "test" / "images")
    (out / "test" / "images").write_text("a file where a folder must go")
    with pytest.raises(GraspmeError, match="cannot write"):
        generate(_req(out, scenes=1), **QUIET)  # the error is raised in a worker process


def test_one_full_size_scene(tmp_path):
    from tests.helpers import load_coco, read_png

    out = tmp_path / "big"
    generate(Request(split="complex", seed=0, subsets=("val",), scenes=1, workers=1, out=out), **QUIET)
    coco = load_coco(out / "val")
    im = coco["images"][0]
    assert (im["width"], im["height"]) == (512, 512)
    assert read_png(out / "val" / im["file_name"]).shape == (512, 512, 3)
    assert len(coco["annotations"]) >= 1


def test_sigkill_mid_run_then_rerun_gives_the_same_bytes(tmp_path):
    import signal
    import time

    args = [sys.executable, "-m", "graspme_bench", "generate", "--split", "simple", "--subset",
            "test", "--scenes", "12", "--workers", "2", "--image-size", "64", "--quiet"]
    subprocess.run([*args, "--out", str(tmp_path / "ref")], check=True, capture_output=True)
    out = tmp_path / "killed"
    proc = subprocess.Popen([*args, "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not list((out / "test" / ".shards").glob("shard-*.json")):
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and its workers, mid-run
    proc.wait()
    assert not (out / "test" / "annotations.json").exists(), "killed too late to test anything"
    subprocess.run([*args, "--out", str(out)], check=True, capture_output=True)
    assert tree_digest(out) == tree_digest(tmp_path / "ref")


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(SPLITS), st.integers(0, 2**32), st.integers(0, 40_000),
       st.sampled_from([("train", "val"), ("train", "test"), ("val", "test")]))
def test_every_subset_draws_its_own_scenes(split, seed, index, pair):
    """Any two subsets of a split, at any seed and index, draw different streams (seeding that
    ignores the subset would give val and test the same scenes); the same key, the same stream."""
    a, b = (scene_rng(split, seed, s, index).integers(0, 2**63, size=4).tolist() for s in pair)
    assert a != b
    assert scene_rng(split, seed, pair[0], index).integers(0, 2**63, size=4).tolist() == a
    other_split = SPLITS[(SPLITS.index(split) + 1) % len(SPLITS)]
    assert scene_rng(other_split, seed, pair[0], index).integers(0, 2**63, size=4).tolist() != a
    assert scene_rng(split, seed + 1, pair[0], index).integers(0, 2**63, size=4).tolist() != a


def test_per_subset_counts_make_what_each_subset_asks(part_root, tmp_path):
    """`--subset val=2 --subset test=3` in one call: the first 2 val and 3 test scenes, the same
    bytes as each made alone with --scenes (test's against the fixture's first 3)."""
    out = tmp_path / "both"
    r = CliRunner().invoke(cli, ["generate", "--split", "part", "--subset", "val=2", "--subset", "test=3",
                                 "--scenes", "1", "--image-size", "128", "--out", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["subsets"] == {"test": 3, "val": 2}
    alone = tmp_path / "alone"
    generate(_req(alone, scenes=3), **QUIET)
    assert tree_digest(out / "test") == tree_digest(alone / "test")
    assert len(json.loads((out / "val" / "annotations.json").read_text())["images"]) == 2


def test_the_merge_writes_scenes_in_index_order_whatever_order_they_come_in(part_ds, tmp_path):
    """Shards finish in any order: the merged files of a subset, written from its records
    reversed, are the generated ones to the byte."""
    from graspme_bench.dataset.layout import ANNOTATIONS, OBJECTS_INDEX, SCENES_INDEX
    from graspme_bench.dataset.writer import read_subset_records, write_subset

    records = read_subset_records(part_ds)
    assert len(records) >= 2
    coco = json.loads((part_ds / ANNOTATIONS).read_bytes())
    write_subset(tmp_path, records[::-1], coco["categories"], coco["info"])
    for name in (ANNOTATIONS, SCENES_INDEX, OBJECTS_INDEX):
        assert (tmp_path / name).read_bytes() == (part_ds / name).read_bytes(), name
