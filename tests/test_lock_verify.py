"""The official bytes are guarded: fresh generation matches the committed lock, and verify
catches changed, missing, extra and corrupted files."""

import json
import shutil

import pytest
from click.testing import CliRunner

from graspme_bench.cli import cli
from graspme_bench.generate import Request, generate
from graspme_bench.generate.verify import verify
from graspme_bench.specs.registry import SPLITS, get_split, read_lock
from tests.lock_regen import lock_mismatches, regenerate


@pytest.mark.parametrize("split", SPLITS)
def test_fresh_generation_matches_the_lock(split):
    """CI's guard: a changed renderer, dependency or code that alters the official bytes fails
    here. Every subset, each at one of its first scenes and one far into it (its middle or its
    last), so that a bug in how a subset or an index draws its seeds shows too."""
    lock = read_lock(split)
    assert lock is not None, f"splits/{split}.lock is missing: run graspme-bench lock"
    assert lock["split_spec_sha256"] == get_split(split).digest, \
        "the spec changed: re-lock and bump the version"
    spec = get_split(split)
    assert lock["benchmark_version"] == spec.benchmark_version
    assert sorted(lock["subsets"]) == sorted(name for name, _ in spec.subsets)
    picks = {}
    for n, (subset, size) in enumerate(spec.subsets):
        entries = {e["index"]: e for e in lock["subsets"][subset]}
        assert {size // 2, size - 1} <= set(entries), "the lock covers the middle and the end"
        picks[subset] = [(3 * n + 1) % lock["scenes_per_subset"], size - 1 if n % 2 else size // 2]
    bad = lock_mismatches(split, regenerate(split, picks))
    assert not bad, "\n".join(bad)


def test_a_lock_mismatch_names_scene_file_field_and_environment():
    """The failure message of the lock tests, on a record altered as another machine would."""
    rec = regenerate("simple", {"test": [0]})[0]
    assert lock_mismatches("simple", [rec]) == []
    image = {**rec["image"], "world_to_camera": [row[:] for row in rec["image"]["world_to_camera"]]}
    image["world_to_camera"][1][0] += 1e-9
    bad = lock_mismatches("simple", [{**rec, "image": image}])
    assert bad[0].startswith("simple/test scene 000000 annotations: image.world_to_camera[1][0] is ")
    assert repr(rec["image"]["world_to_camera"][1][0]) in bad[0]
    assert bad[-1].startswith("environment: ")


@pytest.fixture()
def copy_of(tmp_path, part_root):
    out = tmp_path / "copy"
    shutil.copytree(part_root, out)
    return out


def test_verify_passes_a_fresh_dataset(part_root):
    rep = verify(part_root, sample=2)
    assert rep.ok, rep.problems
    assert any("2 sampled scenes regenerated, identical" in line for line in rep.lines)


def test_verify_seed_chooses_the_scenes_it_regenerates(part_root):
    """--seed travels from the command line to the sample it draws: other seeds, other scenes, and
    the line names them."""
    from click.testing import CliRunner

    from graspme_bench.cli import cli

    drawn = {}
    for seed in (0, 1, 2, 3):
        lines = verify(part_root, sample=2, seed=seed).lines
        line = next(x for x in lines if x.startswith("reproducibility:"))
        assert f"(seed {seed}: test " in line
        drawn[seed] = line.split(f"(seed {seed}: ")[1]
    assert len(set(drawn.values())) > 1
    r = CliRunner().invoke(cli, ["verify", str(part_root), "--sample", "2", "--seed", "3"])
    assert r.exit_code == 0 and f"(seed 3: {drawn[3]}" in r.output, r.output


def test_verify_catches_a_changed_byte(copy_of):
    f = copy_of / "test" / "depth" / "000003.png"
    data = bytearray(f.read_bytes())
    data[-20] ^= 1
    f.write_bytes(bytes(data))
    rep = verify(copy_of, sample=0)
    assert any("changed file" in p and "000003.png" in p for p in rep.problems)


def test_verify_catches_missing_and_extra_files(copy_of):
    (copy_of / "test" / "images" / "000001.png").unlink()
    (copy_of / "test" / "images" / "stray.png").write_bytes(b"x")
    (copy_of / "notes.txt").write_text("x")
    rep = verify(copy_of, sample=0)
    assert any("missing file" in p and "000001.png" in p for p in rep.problems)
    assert any("extra file" in p and "stray.png" in p for p in rep.problems)
    assert any("extra file" in p and "notes.txt" in p for p in rep.problems)


def test_verify_catches_a_truncated_index(copy_of):
    p = copy_of / "test" / "scenes.parquet"
    p.write_bytes(p.read_bytes()[:100])
    rep = verify(copy_of, sample=0)
    assert any("scenes.parquet is damaged: not a Parquet file" in x and "--repair" in x for x in rep.problems)


def test_verify_cli_exit_status(copy_of):
    assert CliRunner().invoke(cli, ["verify", str(copy_of), "--sample", "0"]).exit_code == 0
    (copy_of / "test" / "segmentation" / "000002.png").write_bytes(b"tampered")
    r = CliRunner().invoke(cli, ["verify", str(copy_of), "--sample", "0"])
    assert r.exit_code == 1 and "FAIL changed file" in r.output and "000002.png" in r.output


def test_verify_applies_the_lock_to_official_data(tmp_path):
    out = tmp_path / "official"
    generate(Request(split="unseen", seed=0, subsets=("val",), scenes=2, workers=1, out=out),
             progress=False, log=lambda m: None)
    rep = verify(out, sample=1)
    assert rep.ok, rep.problems
    assert any("2 scenes compared with splits/unseen.lock" in line for line in rep.lines)


def test_verify_names_the_field_that_differs_from_the_lock(tmp_path):
    """A value changed in annotations.json as another machine's last digit would change it:
    verify names the scene, the file and the first differing field with both values."""
    out = tmp_path / "official"
    generate(Request(split="unseen", seed=0, subsets=("val",), scenes=2, workers=1, out=out),
             progress=False, log=lambda m: None)
    f = out / "val" / "annotations.json"
    coco = json.loads(f.read_text())
    before = coco["annotations"][0]["keypoints"][0]
    coco["annotations"][0]["keypoints"][0] = before + 0.0001
    f.write_text(json.dumps(coco))
    rep = verify(out, sample=2)
    msg = [p for p in rep.problems if "official lock" in p]
    assert len(msg) == 1, rep.problems
    scene = coco["annotations"][0]["image_id"] - 1_000_000  # val's image ids start at 1,000,000
    assert f"scene {scene:06d} annotations: annotations[0].keypoints[0] is {before!r} in the lock, " \
           f"{before + 0.0001!r} here" in msg[0]
    assert any(line.startswith("official data: the lock was made with") for line in rep.lines)
    assert any("not reproducible here" in p and "annotations[0].keypoints[0]" in p for p in rep.problems)


@pytest.mark.parametrize("edit", ["delete an annotation", "category", "a keypoint", "an image's K", "area"])
def test_verify_catches_an_edited_annotation_of_any_scene(copy_of, edit):
    """annotations.json edited anywhere, as a careless script or a bad merge would: verify names
    the scene from the per-scene digests of the index, without regenerating anything."""
    f = copy_of / "test" / "annotations.json"
    coco = json.loads(f.read_text())
    rng = __import__("random").Random(edit)
    a = rng.choice(coco["annotations"])
    im = next(i for i in coco["images"] if i["id"] == a["image_id"])
    if edit == "delete an annotation":
        coco["annotations"].remove(a)
    elif edit == "category":
        a["category_id"] = a["category_id"] % len(coco["categories"]) + 1
    elif edit == "a keypoint":
        a["keypoints"][rng.randrange(len(a["keypoints"]) // 3) * 3] += 0.5
    elif edit == "an image's K":
        im["K"][0][0] += 1e-6
    else:
        a["area"] += 1
    f.write_text(json.dumps(coco))
    rep = verify(copy_of, sample=0)
    scene = im["id"] - 2_000_000
    assert any(p.startswith("changed annotations:") and f"scene {scene:06d}" in p for p in rep.problems), \
        rep.problems


def test_verify_says_a_run_is_in_progress_when_the_lock_is_held(tmp_path):
    """A live .lock (a generate writing now) is said in one line with a non-zero exit, not
    reported as an extra file; one a killed run left behind says how to complete the dataset."""
    import fcntl
    import os

    from click.testing import CliRunner

    from graspme_bench.cli import cli
    from graspme_bench.generate import Request, generate

    out = tmp_path / "d"
    generate(Request(split="simple", seed=0, subsets=("test",), scenes=1, workers=1, out=out, image_size=64),
             progress=False, log=lambda m: None)
    fd = os.open(out / ".lock", os.O_CREAT | os.O_RDWR, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running generate holds it
        r = CliRunner().invoke(cli, ["verify", str(out)])
        lines = [x for x in r.output.splitlines() if x.strip()]
        assert r.exit_code == 2 and len(lines) == 1 and "is writing" in lines[0], r.output
    finally:
        os.close(fd)
    r = CliRunner().invoke(cli, ["verify", str(out)])  # the lock file left, no longer held
    assert r.exit_code == 1 and "left by a generate that was stopped" in r.output
    assert "extra file" not in r.output


@pytest.mark.parametrize("size", [1, 2, 3, 7, 8, 9, 50, 1000, 4000])
def test_a_lock_covers_scenes_of_the_subset_its_first_middle_and_last(size):
    from graspme_bench.generate.lock import LOCK_SCENES, lock_indices

    got = lock_indices(size)
    assert got == sorted(set(got)) and set(got) <= set(range(size))
    assert {0, size // 2, size - 1} <= set(got)
    assert set(range(min(LOCK_SCENES, size))) <= set(got) and len(got) <= LOCK_SCENES + 2
