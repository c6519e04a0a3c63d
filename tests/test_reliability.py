"""Faults during generation: kills at many points, Ctrl-C, a crashing worker, a full disk, and
damaged files; every time the folder ends byte-identical to an uninterrupted run, or the user
gets one clear line and nothing half-written."""

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from graspme_bench.generate.verify import verify
from tests.helpers import tree_digest

ARGS = ["--split", "simple", "--subset", "test", "--scenes", "16", "--image-size", "64", "--quiet"]


def _cmd(out, workers, *extra):
    return [sys.executable, "-m", "graspme_bench", "generate", *ARGS, "--workers", str(workers),
            "--out", str(out), *extra]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ref"
    subprocess.run(_cmd(out, 2), check=True, capture_output=True)
    return tree_digest(out)


def _shards(out: Path) -> int:
    return len(list((out / "test" / ".shards").glob("shard-*.json")))


@pytest.mark.parametrize("workers, executor", [(1, "local"), (2, "local"), (2, "ray")])
def test_a_finished_run_leaves_nothing_in_the_temporary_folder(tmp_path, workers, executor):
    """Each pybullet client used to keep its collision meshes in a temporary folder of its own,
    and a worker that leaves by os._exit (a pool's) or is stopped (Ray's) left it behind: one per
    worker per run, thousands in /tmp after a while. (Ray's own session folder is Ray's.)"""
    # short: Ray puts its sockets under TMPDIR, and a socket's path has at most 107 bytes
    tmp = Path(tempfile.mkdtemp(prefix="gt-", dir="/tmp"))
    try:
        argv = [sys.executable, "-m", "graspme_bench", "generate", "--split", "simple", "--subset", "val",
                "--scenes", "3", "--image-size", "32", "--quiet", "--workers", str(workers),
                "--executor", executor, "--out", str(tmp_path / "out")]
        r = subprocess.run(argv, capture_output=True, text=True, env={**os.environ, "TMPDIR": str(tmp)})
        assert r.returncode == 0, r.stderr
        assert (tmp_path / "out" / "val" / "annotations.json").is_file()
        assert sorted(p.name for p in tmp.iterdir() if p.name.startswith("graspme")) == []
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# kill points: (workers, shard records written before the kill; -1: during start-up)
KILLS = [(1, -1), (1, 0), (1, 1), (1, 3), (1, 5), (2, -1), (2, 0), (2, 2), (2, 4), (2, 6)]


@pytest.mark.parametrize("workers, after", KILLS)
def test_sigkill_then_rerun_is_byte_identical(tmp_path, reference, workers, after):
    out = tmp_path / "run"
    # each scene a little slower (same bytes), so that the kill lands while the run is going
    env = {**os.environ, "GRASPME_SCENE_DELAY": "0.05"}
    proc = subprocess.Popen(_cmd(out, workers), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True, env=env)
    deadline = time.monotonic() + 60
    if after < 0:
        time.sleep(0.4)
    else:
        while time.monotonic() < deadline and _shards(out) <= after and proc.poll() is None:
            time.sleep(0.005)
    running = proc.poll() is None
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    # the kill landed mid-run: the process was alive and the subset is not finished
    assert running, "the run ended before the kill"
    assert not (out / "test" / "annotations.json").exists()
    if after >= 0:
        assert _shards(out) > after  # at the intended point: this many shards were written
    subprocess.run(_cmd(out, workers), check=True, capture_output=True)
    assert tree_digest(out) == reference  # and no .shards, .lock or temporary file is left


def test_ctrl_c_stops_cleanly_and_resumes(tmp_path, reference):
    out = tmp_path / "run"
    # each scene 0.25 s slower, so that the run is still going when the signal lands (on a loaded
    # machine the poll below may see the first shard late)
    env = {**os.environ, "GRASPME_SCENE_DELAY": "0.25"}
    # A shell without job control starts background jobs with SIGINT ignored, and the child
    # would inherit that (Python then installs no KeyboardInterrupt handler): give it the default.
    proc = subprocess.Popen(_cmd(out, 2), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and _shards(out) < 1:
        time.sleep(0.005)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C sends to the terminal's process group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err and "to resume" in err
    subprocess.run(_cmd(out, 2), check=True, capture_output=True)
    assert tree_digest(out) == reference


def _session_processes(sid: int) -> list[str]:
    """The processes still alive in session `sid` (the command's, started with a new session)."""
    r = subprocess.run(["ps", "-e", "-o", "sid=,pid=,args="], capture_output=True, text=True)
    return [line for line in r.stdout.splitlines() if line.split() and line.split()[0] == str(sid)]


@pytest.mark.parametrize("sig, whole_group, workers", [
    (signal.SIGTERM, False, 1), (signal.SIGTERM, False, 2), (signal.SIGTERM, True, 2),
    (signal.SIGHUP, False, 2), (signal.SIGHUP, True, 1)])
def test_sigterm_and_sighup_stop_cleanly_and_resume(tmp_path, reference, sig, whole_group, workers):
    """What a scheduler, `timeout` or a container stop sends (to the main process alone, or to
    its whole process group): one line, exit 128 + signal, no worker, forkserver or resource
    tracker left running, the lock released; the same command then ends byte-identical."""
    out = tmp_path / "run"
    env = {**os.environ, "GRASPME_SCENE_DELAY": "0.25"}
    proc = subprocess.Popen(_cmd(out, workers), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env=env)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and _shards(out) < 1 and proc.poll() is None:
        time.sleep(0.005)
    assert proc.poll() is None, "the run ended before the signal"
    if whole_group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert f"stopped by {signal.Signals(sig).name}" in err and "Traceback" not in err, err
    assert err.strip().count("\n") == 0, err
    left = _session_processes(proc.pid)
    for _ in range(50):  # helpers notice their parent is gone within moments
        if not left:
            break
        time.sleep(0.1)
        left = _session_processes(proc.pid)
    assert not left, left
    assert not (out / ".lock").exists()
    subprocess.run(_cmd(out, workers), check=True, capture_output=True)
    assert tree_digest(out) == reference


def test_a_crashed_worker_is_reported_and_its_shard_made_again(tmp_path, reference):
    out = tmp_path / "run"
    env = {**os.environ, "GRASPME_CRASH_ONCE": f"5:{tmp_path / 'crashed'}"}
    r = subprocess.run([*_cmd(out, 2)[:-1], str(out)], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "crashed").exists(), "the fault was not injected"
    assert "a worker process died" in r.stderr
    assert tree_digest(out) == reference


def _truncate(p: Path) -> None:
    p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])


def _edit_json(p: Path, change) -> None:
    import json

    coco = json.loads(p.read_bytes())
    p.write_text(json.dumps(change(coco)))


def _drop_column(p: Path, column: str) -> None:
    import pyarrow.parquet as pq

    table = pq.read_table(p)
    pq.write_table(table.drop_columns([column]), p)


def _one_bbox(coco):
    coco["annotations"][0]["bbox"][0] += 1.5
    return coco


def _no_image(coco):
    coco["images"] = coco["images"][1:]
    return coco


# Each kind of damage a merged or scene file can take: (name, file, how)
DAMAGE = [
    ("image cut short", "test/images/000004.png", _truncate),
    ("depth cut short", "test/depth/000009.png", _truncate),
    ("index cut short", "test/scenes.parquet", _truncate),
    ("object index cut short", "test/objects.parquet", _truncate),
    ("index without a column", "test/scenes.parquet", lambda p: _drop_column(p, "rgb_sha256")),
    ("annotations cut short", "test/annotations.json", _truncate),
    ("annotations of the wrong type", "test/annotations.json", lambda p: _edit_json(p, lambda c: [c])),
    ("annotations without images", "test/annotations.json",
     lambda p: _edit_json(p, lambda c: {k: v for k, v in c.items() if k != "images"})),
    ("one bbox edited", "test/annotations.json", lambda p: _edit_json(p, _one_bbox)),
    ("an image entry removed", "test/annotations.json", lambda p: _edit_json(p, _no_image)),
]


@pytest.mark.slow
@pytest.mark.parametrize("name, victim, damage", DAMAGE, ids=[d[0] for d in DAMAGE])
def test_damaged_file_is_found_by_verify_and_repaired(tmp_path, reference, name, victim, damage):
    """Whatever the damage, verify finds it, --repair makes exactly what verify found again,
    and the folder is then the same bytes as an undamaged run and passes verify."""
    out = tmp_path / "run"
    subprocess.run(_cmd(out, 2), check=True, capture_output=True)
    damage(out / victim)
    assert not verify(out, sample=0).ok, name
    r = subprocess.run(_cmd(out, 2, "--repair"), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "scenes match the index" not in r.stderr, (name, r.stderr)  # it saw what verify saw
    assert tree_digest(out) == reference, name
    assert verify(out, sample=0).ok, name


@pytest.fixture(scope="module")
def clean_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("clean") / "run"
    subprocess.run(_cmd(out, 2), check=True, capture_output=True)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name, victim, damage", DAMAGE, ids=[d[0] for d in DAMAGE])
def test_every_reading_command_gives_one_line_on_a_damaged_dataset(tmp_path, clean_run, name, victim,
                                                                  damage):
    """Every command that reads a dataset, on each kind of damage: one line on stderr, a
    non-zero exit, never a traceback (verify: its report, exit 1)."""
    import json

    from click.testing import CliRunner

    from graspme_bench.cli import cli

    out = tmp_path / "run"
    shutil.copytree(clean_run, out)
    preds = tmp_path / "preds.json"
    coco = json.loads((out / "test" / "annotations.json").read_bytes())
    preds.write_text(json.dumps([{"image_id": a["image_id"], "category_id": a["category_id"], "score": 1.0,
                                  "bbox": a["bbox"], "keypoints": a["keypoints"]}
                                 for a in coco["annotations"]]))
    damage(out / victim)
    test = str(out / "test")
    commands = [
        ["verify", str(out), "--sample", "0"],
        ["score", str(preds), "--data", test],
        ["show", test, "--images", "0-15", "-o", str(tmp_path / "s.png")],
        ["show", test, "--images", "0-15", "--view", "depth", "-o", str(tmp_path / "d.png")],
        ["baseline", "run", "oracle", "--data", test, "-o", str(tmp_path / "o.json")],
        ["baseline", "run", "random", "--data", test, "-o", str(tmp_path / "r.json")],
        ["export", "yolo-pose", str(out), str(tmp_path / "yolo")],
        ["export", "parquet", str(out), str(tmp_path / "pq")],
        ["grasp-eval", str(preds), "--data", test, "--scenes", "16", "--grasps-per-object", "1",
         "--workers", "1", "--quiet"],
    ]
    runner = CliRunner()
    failed = 0
    for argv in commands:
        r = runner.invoke(cli, argv)
        assert not isinstance(r.exception, Exception) or isinstance(r.exception, SystemExit), \
            (name, argv, r.output, r.exception)
        assert "Traceback" not in r.output, (name, argv, r.output)
        if r.exit_code != 0:
            failed += 1
            lines = [x for x in r.output.strip().splitlines() if x.startswith("error:")]
            assert argv[0] == "verify" or len(lines) == 1, (name, argv, r.output)
    assert failed >= 1, name  # the damage is seen by some command, not silently read
    # the torch dataset, a Python reader: a GraspmeError, never another exception
    pytest.importorskip("torch")
    from graspme_bench.errors import GraspmeError
    from graspme_bench.torch_data import GraspmeDataset

    try:
        ds = GraspmeDataset(out / "test")
        for i in range(len(ds)):
            ds[i]
    except GraspmeError:
        pass


@pytest.fixture()
def tiny_disk(tmp_path):
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    yield mnt
    subprocess.run(["umount", str(mnt)], capture_output=True)


def test_full_disk_gives_one_line_and_no_half_file(tiny_disk):
    out = tiny_disk / "data"
    r = subprocess.run(_cmd(out, 1)[:-2] + ["--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert "No space left on device" in r.stderr and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0
    for f in out.rglob("*.png"):  # every PNG under a final name is whole
        data = f.read_bytes()
        assert data.endswith(b"IEND\xaeB`\x82"), f
    assert not list(out.rglob("*.tmp"))


def test_a_million_detections_on_one_image_are_cut_to_100(tmp_path, part_ds):
    import json

    from graspme_bench.score.api import score_file

    rec = '{"image_id":2000000,"category_id":1,"score":%s,"bbox":[1,2,3,4]}'
    p = tmp_path / "many.json"
    p.write_text("[" + ",".join(rec % (i / 1e6) for i in range(10**6)) + "]")
    rep = score_file(p, data=part_ds, log=lambda m: None)
    assert rep["predictions"]["records"] == 100 and "more than 100" in rep["warnings"][0]
    assert json.dumps(rep)


def test_a_huge_file_is_refused_before_it_is_read(tmp_path, part_ds, monkeypatch):
    from graspme_bench.errors import GraspmeError
    from graspme_bench.score.api import score_file

    p = tmp_path / "huge.json"
    with open(p, "wb") as f:
        f.truncate(1100 * 2**20)  # 1.1 GB, sparse: nothing is written
    real = Path.read_bytes

    def guarded(self):
        assert self != p, "the huge file was read"
        return real(self)

    monkeypatch.setattr(Path, "read_bytes", guarded)
    with pytest.raises(GraspmeError, match="more than the limit of 512 MB"):
        score_file(p, data=part_ds, log=lambda m: None)


# the damage a plain rerun sees without hashing the images (the merged files, the COCO digests)
CHEAP = {"index cut short", "object index cut short", "index without a column", "annotations cut short",
         "annotations of the wrong type", "annotations without images", "one bbox edited",
         "an image entry removed"}


@pytest.mark.parametrize("name, victim, damage", [d for d in DAMAGE if d[0] in CHEAP],
                         ids=[d[0] for d in DAMAGE if d[0] in CHEAP])
def test_a_plain_rerun_on_a_damaged_dataset_says_repair(tmp_path, clean_run, name, victim, damage):
    """A plain `generate` rerun does not call a damaged subset complete: one line naming the
    damage and --repair, exit 2, nothing touched; verify's line names the repair, not verify."""
    out = tmp_path / "run"
    shutil.copytree(clean_run, out)
    damage(out / victim)
    before = tree_digest(out)
    r = subprocess.run(_cmd(out, 1), capture_output=True, text=True)
    assert r.returncode == 2, (name, r.stderr)
    last = r.stderr.strip().splitlines()[-1]
    assert "is damaged" in last and "--repair" in last and "nothing to do" not in r.stderr, (name, r.stderr)
    assert "Traceback" not in r.stderr
    assert tree_digest(out) == before
    for p in verify(out, sample=0).problems:
        assert "graspme-bench verify" not in p, p
