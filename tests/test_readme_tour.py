"""The README's tour, run top to bottom as written, on tiny sizes: every `graspme-bench` line of
its two tour blocks, in order, in one folder, with only the sizes made small (scenes, image
size, iterations) and the leaderboard pointed at a folder whose "official" data is this tiny
one. A line that fails, or that needs a step the tour does not show, fails the test."""

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# what makes a line tiny: (a pattern in the command, what to put after it)
TINY = [
    (r"^generate --split part --seed 0$", " --scenes 4 --image-size 64 --workers 1 --quiet"),
    (r"^generate --split simple ", None),  # replaced below
    (r"^objects check-grasps$", " cuboid --instances 1 --poses 1 --grasps 1 --workers 1"),
    (r"^objects show ", " --instances 1 --size 96"),
    (r"^baseline train maskrcnn ", " --iterations 1 --image-size 64 --batch-size 1 --out runs/tiny"),
    (r"^grasp-eval ", " --grasps-per-object 1 --scenes 2 --quiet"),
    (r"^verify ", " --sample 1"),
]


def _tour_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    tour = text[text.index("## A short tour"):text.index("## Citation")]
    cmds = []
    for block in re.findall(r"```bash\n(.*?)```", tour, re.S):
        for line in block.splitlines():
            line = line.split("  #")[0].strip()
            if "&&" in line:
                line = line.split("&&")[-1].strip()  # the install half is CI's business
            if line.startswith("graspme-bench "):
                cmds.append(line[len("graspme-bench "):])
    return cmds


def _tiny(cmd: str, board: Path) -> str:
    if cmd.startswith("generate --split simple "):
        return "generate --split simple --subset test --scenes 2 --image-size 64 --workers 1 --quiet"
    for pattern, extra in TINY:
        if extra and re.search(pattern, cmd):
            cmd += extra
    cmd = cmd.replace("--image 17", "--image 1")
    if cmd.startswith("leaderboard "):
        cmd += f" --root {board}"
    return cmd


@pytest.mark.slow
def test_the_readme_tour_runs_top_to_bottom(tmp_path):
    pytest.importorskip("torch", reason="the tour trains the Mask R-CNN baseline")
    cmds = _tour_commands()
    assert len(cmds) >= 18 and cmds[0] == "objects list"
    board = tmp_path / "board"
    (board / "entries").mkdir(parents=True)
    env = {**os.environ, "GRASPME_CACHE": str(tmp_path / "cache")}
    for cmd in cmds:
        cmd = _tiny(cmd, board)
        if cmd.startswith("leaderboard add"):
            # the tiny part/test stands in for the official one on this leaderboard
            digest = __import__("hashlib").sha256(
                (tmp_path / "data/part/test/annotations.json").read_bytes()).hexdigest()
            (board / "official.json").write_text(json.dumps({"part/test": digest}))
        if "--split part --subset test --seed 0" in cmd and cmd.startswith("score"):
            # "official ground truth, cached": the cache holds the (tiny) official data already
            cached = tmp_path / "cache" / "datasets" / "part-seed0"
            cached.parent.mkdir(parents=True, exist_ok=True)
            if not cached.exists():
                cached.symlink_to(tmp_path / "data" / "part", target_is_directory=True)
        r = subprocess.run([sys.executable, "-m", "graspme_bench", *shlex.split(cmd)], cwd=tmp_path,
                           env=env, capture_output=True, text=True, timeout=600)
        # check-grasps exits 1 when a type misses its target; one cuboid grasp is no verdict
        ok = r.returncode == 0 or (cmd.startswith("objects check-grasps") and r.returncode == 1)
        assert ok and "Traceback" not in r.stderr, (cmd, r.returncode, r.stderr[-2000:])
    for f in ("o.png", "preds.json", "report.json", "fig.png", "depth.png", "grasps.json", "grasps.png",
              "data/part-yolo/data.yaml", "runs/tiny/model_final.pt"):
        assert (tmp_path / f).exists(), f
    assert len(list((board / "entries").glob("*.json"))) == 1 and (board / "README.md").exists()
