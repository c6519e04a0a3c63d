"""objects check-grasps: a definition whose manifold a gripper can close on holds, one it cannot
(wider than the 85 mm opening) does not; the report depends on the seed, not the workers."""

import json

from click.testing import CliRunner

from graspme_bench.cli import cli
from graspme_bench.grasp.check import check_grasps, sample_manifold_3d

# A rod 3.5 cm across, its manifold its axis: the fingers close across 3.5 cm.
ROD_DEF = """
name = "rod"
set = "complex"
manifold = "line"
[params]
length = [0.12, 0.16]
[[parts]]
kind = "cylinder"
radius = 0.0175
height = "length"
[[keypoints]]
at = [0, 0, "-length/2 + 0.02"]
inside = true
[[keypoints]]
at = [0, 0, "length/2 - 0.02"]
inside = true
"""

# A slab 12 x 12 cm, 2 cm thick: its manifold runs along its middle, so the fingers must close
# across 12 cm: more than the gripper opens.
SLAB_DEF = """
name = "slab"
set = "complex"
manifold = "line"
[params]
side = [0.115, 0.125]
[[parts]]
kind = "box"
size = ["side", "side", 0.02]
[[keypoints]]
at = ["-side/2 + 0.02", 0, 0]
inside = true
[[keypoints]]
at = ["side/2 - 0.02", 0, 0]
inside = true
"""


def _defs(tmp_path):
    d = tmp_path / "defs"
    d.mkdir()
    (d / "rod.toml").write_text(ROD_DEF)
    (d / "slab.toml").write_text(SLAB_DEF)
    return d


def test_graspable_and_ungraspable_definitions(tmp_path):
    defs = _defs(tmp_path)
    out = tmp_path / "report.json"
    r = CliRunner().invoke(cli, ["objects", "check-grasps", "--defs", str(defs), "--instances", "2",
                                 "--poses", "2", "--grasps", "3", "--json", str(out)])
    assert r.exit_code == 1, r.output  # the slab misses its target
    rep = json.loads(out.read_text())["types"]
    assert set(rep) == {"slab", "rod"}
    assert rep["rod"]["trials"] == rep["slab"]["trials"] == 12
    assert rep["rod"]["success"] >= 0.9 and rep["rod"]["passes"]
    assert rep["slab"]["success"] <= 0.2 and not rep["slab"]["passes"]
    assert "BELOW" in r.output and "rod" in r.output


def test_report_independent_of_workers(tmp_path):
    defs = _defs(tmp_path)
    a = check_grasps(None, 1, 2, 2, seed=3, workers=1, defs_dir=defs, progress=False)
    b = check_grasps(None, 1, 2, 2, seed=3, workers=2, defs_dir=defs, progress=False)
    assert a == b


def test_manifold_sampling_3d():
    import numpy as np

    rng = np.random.default_rng(0)
    line = np.array([[0, 0, 0], [0.1, 0, 0], [0.1, 0.3, 0]], float)  # lengths 0.1 and 0.3
    pts, dirs = sample_manifold_3d(line, "line", 4000, rng)
    on_second = pts[:, 1] > 1e-9
    assert abs(on_second.mean() - 0.75) < 0.03  # uniform by arc length
    assert np.allclose(dirs[on_second], [0, 1, 0])
    sq = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    pts, _ = sample_manifold_3d(sq, "surface", 4000, rng)
    assert (pts[:, :2] >= 0).all() and (pts[:, :2] <= 1).all()
    assert abs((pts[:, 0] < 0.5).mean() - 0.5) < 0.03 and abs((pts[:, 1] < 0.5).mean() - 0.5) < 0.03
