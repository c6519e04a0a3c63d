import io

from click.testing import CliRunner
from PIL import Image

from graspme_bench.cli import cli as main


def test_objects_list_shows_all_types():
    r = CliRunner().invoke(main, ["objects", "list"])
    assert r.exit_code == 0, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 2 + 14
    for name in ["cuboid", "guitar", "pliers", "mug"]:
        assert any(line.startswith(name) for line in lines)


def test_objects_show_writes_a_png(tmp_path):
    out = tmp_path / "g.png"
    r = CliRunner().invoke(main, ["objects", "show", "mug", "cuboid", "--instances", "2",
                                  "--size", "96", "-o", str(out)])
    assert r.exit_code == 0, r.output
    img = Image.open(io.BytesIO(out.read_bytes()))
    assert img.format == "PNG" and img.size[0] > 2 * 96
    # not a blank picture: the objects and the black manifold lines are there
    px = img.convert("L").getextrema()
    assert px[0] < 40 and px[1] > 200


def test_objects_show_unknown_name():
    r = CliRunner().invoke(main, ["objects", "show", "spoon", "-o", "x.png"])
    assert r.exit_code == 2 and "unknown object type 'spoon'" in r.output
