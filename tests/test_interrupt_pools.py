"""Ctrl-C (SIGINT) to the main process alone of a command that runs worker processes: it stops
its workers at once and ends in the CLI's one line, exit 130, no traceback, no process left."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from graspme_bench.baselines.oracle import plugin as oracle


def _children(pid: int) -> list[int]:
    r = subprocess.run(["ps", "-e", "-o", "pid=,ppid="], capture_output=True, text=True)
    pairs = [tuple(map(int, line.split())) for line in r.stdout.splitlines() if line.strip()]
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in pairs if pp == p]
        out += kids
        todo += kids
    return out


def _alive(pids: list[int]) -> list[int]:
    alive = []
    for p in pids:
        try:
            os.kill(p, 0)
        except ProcessLookupError:
            continue
        with open(f"/proc/{p}/stat") as f:  # a zombie is gone for our purpose
            if f.read().split()[2] != "Z":
                alive.append(p)
    return alive


@pytest.mark.parametrize("command", ["grasp-eval", "clutter"])
def test_sigint_to_the_main_process_stops_the_workers_in_one_line(tmp_path, part_ds, command):
    preds = tmp_path / "preds.json"
    preds.write_text(json.dumps(oracle.predict(part_ds, {})))
    argv = {"grasp-eval": ["grasp-eval", str(preds), "--data", str(part_ds), "--grasps-per-object", "12",
                           "--workers", "2", "--json", str(tmp_path / "g.json")],
            "clutter": ["clutter", "oracle", "--data", str(part_ds), "--scenes", "7", "--workers", "2",
                        "--json", str(tmp_path / "c.json")]}[command]
    proc = subprocess.Popen([sys.executable, "-m", "graspme_bench", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    workers = []
    while time.monotonic() < deadline and proc.poll() is None:
        workers = _children(proc.pid)
        if len(workers) >= 3:  # the forkserver and its two workers
            break
        time.sleep(0.05)
    assert proc.poll() is None, "finished before it could be interrupted"
    time.sleep(1.0)  # the workers are busy with their first tasks
    t0 = time.monotonic()
    os.kill(proc.pid, signal.SIGINT)  # the main process alone
    _, err = proc.communicate(timeout=60)
    took = time.monotonic() - t0
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err.strip().splitlines()[-1], err
    assert took < 10, took  # not after the workers' tasks
    time.sleep(0.5)
    assert _alive(_children(proc.pid) + workers) == []
    assert not (tmp_path / "g.json").exists() and not (tmp_path / "c.json").exists()
