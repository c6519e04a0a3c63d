"""The mistakes users make, walked through the real command line: each gets one line on
stderr naming what is wrong, exit status 2, and never a traceback; and paths a command will
write are checked before its work starts."""

import json
import subprocess
import sys

import pytest

from graspme_bench.baselines.oracle import plugin as oracle


@pytest.fixture(scope="module")
def files(tmp_path_factory, part_root):
    d = tmp_path_factory.mktemp("mistakes")
    preds = d / "preds.json"
    preds.write_text(json.dumps(oracle.predict(part_root / "test", {})))
    (d / "empty").mkdir()
    (d / "a_file").write_text("x")
    (d / "full").mkdir()
    (d / "full" / "notes.txt").write_text("someone's files")
    return d, preds


def _cases(d, preds, data):
    test = str(data / "test")
    return [
        # (argv, words the one line must hold)
        (["leaderboard", "add", str(preds), "--method", "M"], "not a score report"),
        (["export", "yolo-pose", str(data), str(d / "a_file" / "out")], "not a writable folder"),
        (["export", "yolo-pose", str(data), str(d / "a_file")], "is a file"),
        (["export", "parquet", str(data), str(d / "a_file" / "x" / "y")], "not a writable folder"),
        (["export", "yolo-seg", str(d / "empty"), str(d / "o")], "empty folder"),
        (["score", str(preds), "--data", str(d / "empty")], "empty folder"),
        (["score", str(preds), "--data", str(d / "nowhere")], "does not exist"),
        (["score", str(preds), "--data", str(data)], "name its subset"),
        (["score", str(preds), "--data", test, "--split", "simple"], "conflicts with --data"),
        (["score", str(preds), "--data", test, "--seed", "3"], "conflicts with --data"),
        (["score", str(preds), "--data", test, "--json", str(d / "nowhere" / "r.json")], "does not exist"),
        (["score", str(d / "missing.json"), "--data", test], "no predictions file"),
        (["baseline", "run", "oracle", "--data", str(data), "--subset", "val", "-o", str(d / "p.json")],
         "has no val subset (it has: test)"),
        (["baseline", "run", "oracle", "--data", test, "-o", str(d / "a_file" / "p.json")], "is a file"),
        (["baseline", "run", "nosuch", "--data", test, "-o", str(d / "p.json")], "nosuch"),
        (["grasp-eval", str(preds), "--data", test, "--json", str(d / "nowhere" / "g.json")],
         "does not exist"),
        (["grasp-eval", str(preds), "--data", str(d / "empty")], "empty folder"),
        (["show", test, "--image", "0", "-o", str(d / "nowhere" / "x.png")], "does not exist"),
        (["show", test, "--image", "0", "-o", str(d / "x.gif")], "write .png, .jpg or .webp"),
        (["show", str(data), "--image", "0", "-o", str(d / "x.png")], "name its subset"),
        (["verify", str(d / "empty")], "empty folder"),
        (["leaderboard", "check", "--root", str(d / "nowhere")], "no leaderboard at"),
        (["objects", "check-grasps", "nosuch"], "unknown object type"),
        (["objects", "check-grasps", "cuboid", "--json", str(d / "nowhere" / "c.json")], "does not exist"),
        (["generate", "--split", "nosuch"], "nosuch"),
        (["generate", "--split", "part", "--subset", "test=1", "--address", "10.0.0.1:6379", "--out",
          str(d / "g")], "for --executor ray"),
        (["score", str(preds), "--bogus-flag"], "bogus"),
        (["export", "yolo-pose", str(data), str(d / "full")], "holds no earlier export"),
        (["baseline", "run", "ultralytics", "--weights", str(preds), "--data", test, "-o", str(d / "p.json")],
         "is not Ultralytics weights"),
        (["baseline", "run", "maskrcnn", "--checkpoint", str(d / "missing.pt"), "--data", test, "-o",
          str(d / "p.json")], "no checkpoint file"),
        # a negative seed: one line, not numpy's traceback from SeedSequence
        (["baseline", "run", "random", "--data", test, "--seed", "-3", "-o", str(d / "p.json")], "x>=0"),
        (["grasp-eval", str(preds), "--data", test, "--seed", "-1"], "x>=0"),
        (["clutter", "random", "--data", test, "--grasp-seed", "-1"], "x>=0"),
        (["generate", "--split", "part", "--seed", "-1", "--out", str(d / "g")], "x>=0"),
    ]


def test_every_mistake_gets_one_line_and_exit_2(files, part_root):
    d, preds = files
    for argv, words in _cases(d, preds, part_root):
        r = subprocess.run([sys.executable, "-m", "graspme_bench", *argv], capture_output=True, text=True,
                           timeout=120)
        lines = [x for x in r.stderr.splitlines() if x.strip() and not x.startswith("Usage:")
                 and not x.startswith("Try ")]
        assert r.returncode == 2, (argv, r.returncode, r.stderr)
        assert "Traceback" not in r.stderr, (argv, r.stderr)
        assert len(lines) == 1 and words in lines[0], (argv, r.stderr)
    assert not (d / "nowhere").exists() and not (d / "p.json").exists() and not (d / "g").exists()
    assert [p.name for p in (d / "full").iterdir()] == ["notes.txt"]


def test_a_subset_folder_and_a_dataset_folder_with_subset_are_alike(files, part_root, tmp_path):
    d, preds = files
    run = [sys.executable, "-m", "graspme_bench"]
    a = subprocess.run([*run, "score", str(preds), "--data", str(part_root / "test")],
                       capture_output=True, text=True)
    b = subprocess.run([*run, "score", str(preds), "--data", str(part_root), "--subset", "test"],
                       capture_output=True, text=True)
    assert a.returncode == b.returncode == 0 and a.stdout == b.stdout
    r = subprocess.run([*run, "verify", str(part_root / "test"), "--sample", "0"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and "verifying the dataset" in r.stderr, r.stderr
    r = subprocess.run([*run, "show", str(part_root), "--subset", "test", "--image", "0",
                        "-o", str(tmp_path / "x.jpg")], capture_output=True, text=True)
    assert r.returncode == 0 and (tmp_path / "x.jpg").read_bytes()[:3] == b"\xff\xd8\xff"  # a JPEG


def test_every_command_help_ends_with_examples():
    import click
    from click.testing import CliRunner

    from graspme_bench.cli import PluginCommands, cli

    def walk(group, prefix):  # `baseline run` and `baseline train` list a command per plugin
        ctx = click.Context(group)
        for name in group.list_commands(ctx):
            cmd = group.get_command(ctx, name)
            if isinstance(cmd, click.Group):
                if isinstance(cmd, PluginCommands):  # a command users run, with a plugin name
                    yield [*prefix, name]
                yield from walk(cmd, [*prefix, name])
            else:
                yield [*prefix, name]

    paths = list(walk(cli, []))
    assert len(paths) > 20 and ["baseline", "run", "random"] in paths
    assert ["baseline", "train", "maskrcnn"] in paths
    for path in paths:
        out = CliRunner().invoke(cli, [*path, "--help"]).output
        assert "Examples:" in out, path
        assert "graspme-bench" in out.rsplit("Examples:", 1)[1], path


def test_a_long_official_step_says_what_it_will_do(monkeypatch):
    """generate --split part --seed 0 (40,000 scenes) says up front how many, where, how much
    disk and time, and how to make less; a small run says nothing of the kind."""
    from click.testing import CliRunner

    import graspme_bench.generate.run as gen
    from graspme_bench.cli import cli

    calls = []
    monkeypatch.setattr(gen, "generate", lambda req, **kw: calls.append(req))
    r = CliRunner().invoke(cli, ["generate", "--split", "part", "--seed", "0", "--workers", "2"])
    assert r.exit_code == 0, r.output
    assert "part: 40,000 scenes (train 32,000, val 4,000, test 4,000) into data/part" in r.output
    assert " GB and " in r.output and "--subset and --scenes make less" in r.output
    r = CliRunner().invoke(cli, ["generate", "--split", "part", "--subset", "test", "--scenes", "20"])
    assert r.exit_code == 0 and "scenes (" not in r.output and len(calls) == 2


def test_a_stopped_command_that_keeps_nothing_does_not_promise_to_resume(monkeypatch, part_root, capsys,
                                                                          tmp_path):
    """grasp-eval and score start over when run again; only generate and baseline train resume."""
    import graspme_bench.grasp.evaluate as evaluate
    from graspme_bench import cli

    def stop(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(evaluate, "grasp_eval", stop)
    monkeypatch.setitem(cli._RESUMES, "now", False)
    preds = tmp_path / "preds.json"
    preds.write_text("[]")
    with pytest.raises(SystemExit) as e:
        cli.main(["grasp-eval", str(preds), "--data", str(part_root / "test")])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 130 and len(err.splitlines()) == 1
    assert "start over" in err and "resume" not in err


def test_a_score_stopped_while_it_generates_the_ground_truth_says_a_rerun_resumes(monkeypatch, part_ds,
                                                                                  capsys, tmp_path):
    """score stopped while it makes the official ground truth in the cache: a rerun resumes that
    (generate keeps each finished shard), so the line says so, not "start over"."""
    import graspme_bench.generate.run as gen
    from graspme_bench import cli

    def stop(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(gen, "generate", stop)
    monkeypatch.setitem(cli._RESUMES, "now", False)
    monkeypatch.setenv("GRASPME_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    preds = tmp_path / "preds.json"
    preds.write_text(json.dumps(oracle.predict(part_ds, {})))
    with pytest.raises(SystemExit) as e:
        cli.main(["score", str(preds), "--split", "part", "--subset", "test", "--seed", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 130 and "again to resume" in err[-1] and "start over" not in err[-1]


def test_no_command_overwrites_its_input_or_a_dataset_file(tmp_path, part_root):
    """Every command that writes refuses, with one line and exit 2 and before any work, an
    output that is one of its inputs or lies inside a dataset folder (annotations, index,
    images), and leaves every file as it was: score, baseline run (a grasp planner's too), show,
    grasp-eval, convert, export, leaderboard add and add-planner."""
    import hashlib
    import shutil

    from click.testing import CliRunner

    from graspme_bench.cli import cli

    data = tmp_path / "part"
    shutil.copytree(part_root, data)
    preds = tmp_path / "preds.json"
    preds.write_text(json.dumps(oracle.predict(data / "test", {})))
    names = tmp_path / "data.yaml"
    names.write_text("names:\n  0: banana\n")
    board = tmp_path / "board"
    (board / "entries").mkdir(parents=True)
    (board / "official.json").write_text(json.dumps(
        {"part/test": hashlib.sha256((data / "test" / "annotations.json").read_bytes()).hexdigest()}))
    report = board / "entries" / "part-test-m.json"
    before = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in [*data.rglob("*"), preds]
              if p.is_file()}
    ann, test = str(data / "test" / "annotations.json"), str(data / "test")
    cases = [
        (["score", str(preds), "--data", str(data / "test"), "--json", str(preds)], "command's input"),
        (["score", str(preds), "--data", str(data / "test"), "--json", ann], "dataset folder"),
        (["baseline", "run", "random", "--data", str(data), "--subset", "test", "-o", ann], "dataset folder"),
        (["baseline", "run", "random", "--data", str(data), "--subset", "test", "--boxes", str(preds),
          "-o", str(preds)], "command's input"),
        (["show", test, "--image", "0", "-o", str(data / "test" / "x.png")], "dataset folder"),
        (["show", test, "--image", "0", "--preds", str(preds), "-o", str(tmp_path / "x.png")], None),
        (["grasp-eval", str(preds), "--data", test, "--json", str(preds)], "command's input"),
        (["convert", "ultralytics", str(preds), "--names", str(names), "--data", test, "-o", str(preds)],
         "command's input"),
        (["export", "yolo-pose", str(data), str(data / "test" / "yolo")], "dataset folder"),
        (["export", "parquet", str(data), str(data)], "dataset folder"),
        (["baseline", "run", "depth-planner", "--data", str(data), "--subset", "test", "-o", ann],
         "dataset folder"),
    ]
    runner = CliRunner()
    for argv, words in cases:
        r = runner.invoke(cli, argv)
        if words is None:  # an ordinary output beside the inputs: written
            assert r.exit_code == 0, (argv, r.output)
            continue
        assert r.exit_code == 2 and words in r.output and "Traceback" not in r.output, (argv, r.output)
    scored = tmp_path / "report.json"
    assert runner.invoke(cli, ["score", str(preds), "--data", str(data / "test"), "--json",
                               str(scored)]).exit_code == 0
    shutil.copy(scored, report)
    r = runner.invoke(cli, ["leaderboard", "add", str(report), "--predictions", str(preds), "--method", "M",
                            "--root", str(board)])
    assert r.exit_code == 2 and "its own input" in r.output, r.output
    planner = board / "planners" / "part-test-m.json"  # a grasp report where its entry would go
    planner.parent.mkdir()
    planner.write_text(json.dumps({"methods": {}, "ground_truth": {"split": "part", "subset": "test"}}))
    kept = planner.read_bytes()
    r = runner.invoke(cli, ["leaderboard", "add-planner", str(planner), "--method", "M",
                            "--root", str(board)])
    assert r.exit_code == 2 and "its own input" in r.output and planner.read_bytes() == kept, r.output
    after = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in [*data.rglob("*"), preds] if p.is_file()}
    assert after == before


def test_an_existing_output_is_replaced_only_with_force(files, part_root, tmp_path):
    """One rule for every command's output file: an existing one is left as it was and named in
    one line (exit 2) before any work; --force replaces it."""
    d, preds = files
    test = str(part_root / "test")
    for argv in (["baseline", "run", "random", "--data", test, "-o", "{out}"],
                 ["score", str(preds), "--data", test, "--json", "{out}"],
                 ["grasp-eval", str(preds), "--data", test, "--scenes", "1", "--grasps-per-object", "1",
                  "--workers", "1", "--json", "{out}"],
                 ["show", test, "--image", "0", "-o", "{out}.png"]):
        out = tmp_path / f"{argv[0]}-existing"
        target = out.with_suffix(".png") if argv[0] == "show" else out
        target.write_bytes(b"someone's results")
        args = [a.format(out=out) for a in argv]
        r = subprocess.run([sys.executable, "-m", "graspme_bench", *args], capture_output=True, text=True)
        assert r.returncode == 2, (argv, r.stderr)
        assert r.stderr.strip().splitlines() == [f"error: {target} exists and is not replaced: name another "
                                                 f"file, or give --force to replace it"], r.stderr
        assert target.read_bytes() == b"someone's results"
        r = subprocess.run([sys.executable, "-m", "graspme_bench", *args, "--force"], capture_output=True,
                           text=True)
        assert r.returncode == 0, (argv, r.stderr)
        assert target.read_bytes() != b"someone's results"


def test_every_help_example_parses(tmp_path, monkeypatch):
    """Each `graspme-bench ...` example the help texts show is one the CLI accepts as written
    (its options exist, required ones given): parsed by click down to the command, not run.
    Its paths are made (empty) first, so that options that must name an existing file parse."""
    import shlex
    import warnings

    import click

    from graspme_bench.cli import EXAMPLES, cli

    monkeypatch.chdir(tmp_path)
    lines = [c.split("#")[0].strip() for _, line in EXAMPLES for c in line.split("&&")]
    lines = [c for c in lines if c.startswith("graspme-bench ")]
    assert len(lines) > 40
    for line in lines:
        words = shlex.split(line)
        for w in words[1:]:
            if not w.startswith("-") and ("/" in w or "." in w) and "://" not in w and not w.startswith("."):
                p = tmp_path / w
                if p.suffix:
                    p.parent.mkdir(parents=True, exist_ok=True)
                    p.touch()
                else:
                    p.mkdir(parents=True, exist_ok=True)
        cmd, args, parent = cli, words[1:], None
        while isinstance(cmd, click.Group):
            ctx = cmd.make_context(cmd.name, list(args), parent=parent, resilient_parsing=True)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                rest = ctx.protected_args + ctx.args
            _, cmd, args = cmd.resolve_command(ctx, rest)
            assert cmd is not None, line
            parent = ctx
        try:
            cmd.make_context(cmd.name, list(args), parent=parent)
        except click.UsageError as e:
            raise AssertionError(f"{line}: {e}") from None
