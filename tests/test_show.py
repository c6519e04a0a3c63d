import io
import json

import pytest
from click.testing import CliRunner
from PIL import Image

from graspme_bench.baselines import registry
from graspme_bench.baselines.random_keypoints import plugin as random_baseline
from graspme_bench.cli import cli


def _png(path):
    img = Image.open(io.BytesIO(path.read_bytes()))
    assert img.format == "PNG"
    return img


@pytest.mark.parametrize("view", ["rgb", "depth", "segmentation"])
def test_show_ground_truth_each_view(tmp_path, part_ds, view):
    out = tmp_path / f"{view}.png"
    r = CliRunner().invoke(cli, ["show", str(part_ds), "--image", "2", "--view", view, "-o", str(out)])
    assert r.exit_code == 0, r.output
    img = _png(out)
    assert img.size[0] >= 128 and img.convert("L").getextrema()[1] > 100


def test_show_with_predictions_side_by_side(tmp_path, part_ds):
    preds = tmp_path / "p.json"
    preds.write_text(json.dumps(registry.run(random_baseline, part_ds, {})))
    one = tmp_path / "one.png"
    r = CliRunner().invoke(cli, ["show", str(part_ds), "--image", "1", "-o", str(one)])
    assert r.exit_code == 0
    both = tmp_path / "both.png"
    r = CliRunner().invoke(cli, ["show", str(part_ds), "--images", "0-3", "--preds", str(preds),
                                 "--score-min", "0", "-o", str(both)])
    assert r.exit_code == 0, r.output
    assert _png(both).size[0] > 3 * _png(one).size[0]  # 2 scenes x (truth | predictions) a row


def test_show_random_and_errors(tmp_path, part_ds):
    out = tmp_path / "r.png"
    assert CliRunner().invoke(cli, ["show", str(part_ds), "--random", "3", "-o", str(out)]).exit_code == 0
    out = tmp_path / "r2.png"  # (an existing output is never replaced without --force)
    r = CliRunner().invoke(cli, ["show", str(part_ds), "--image", "999", "-o", str(out)])
    assert r.exit_code == 2 and "no scene 999" in r.output
    r = CliRunner().invoke(cli, ["show", str(part_ds), "-o", str(out)])
    assert r.exit_code == 2 and "one of --image, --images or --random" in r.output


def test_the_grasp_cells_caption_names_where_its_grasps_came_from():
    """The caption is read at PIL's default font, where a space is one pixel: 'predictions grasps'
    read as 'predictionsgrasps' (issue 46). The source is said in words, with the held count."""
    from graspme_bench.viz.show import grasp_caption

    trials = [{"held": True}, {"held": False}, {"held": True}]
    assert grasp_caption(0, "predictions", trials) == "0: grasps from the predictions (2/3 held)"
    assert grasp_caption(4, "ground_truth", trials[:1]) == "4: grasps from the ground truth (1/1 held)"
    assert grasp_caption(1, "random", []) == "1: grasps from random points (0/0 held)"


def test_show_takes_an_image_id_as_well_as_a_scene_index(tmp_path, part_ds):
    """`--image 2000001` (the COCO image id score and predictions use) is scene 1 of test (issue 44)."""
    from click.testing import CliRunner

    from graspme_bench.cli import cli
    from graspme_bench.dataset.layout import image_id

    a, b = tmp_path / "a.png", tmp_path / "b.png"
    runner = CliRunner()
    assert runner.invoke(cli, ["show", str(part_ds), "--image", "1", "-o", str(a)]).exit_code == 0
    r = runner.invoke(cli, ["show", str(part_ds), "--image", str(image_id("test", 1)), "-o", str(b)])
    assert r.exit_code == 0, r.output
    assert a.read_bytes() == b.read_bytes()
    r = runner.invoke(cli, ["show", str(part_ds), "--image", str(image_id("val", 1)), "-o", str(b),
                            "--force"])
    assert r.exit_code == 2 and "image ids 2000000 to 2000006" in r.output


def test_image_ranges_are_inclusive_and_bad_ones_refused():
    from graspme_bench.errors import GraspmeError
    from graspme_bench.viz.show import parse_images

    assert parse_images("0-3") == [0, 1, 2, 3]
    assert parse_images("5") == [5] and parse_images("2-2") == [2]
    assert parse_images("1,4,9") == [1, 4, 9] and parse_images("0-1,7") == [0, 1, 7]
    for bad in ("3-1", "a", "1-", ""):
        with pytest.raises(GraspmeError, match="expected e.g. 17, 0-15 or 1,4,9"):
            parse_images(bad)
