"""Malformed object definitions and split specs are refused with one line naming file and field."""

import shutil

import pytest
from click.testing import CliRunner

from graspme_bench.cli import cli as main
from graspme_bench.errors import DefinitionError
from graspme_bench.resources import data_dir
from graspme_bench.specs import load_object_def, load_split_spec
from graspme_bench.specs.expr import ExpressionError, evaluate
from tests.helpers import STICK_DEF as GOOD  # noqa: E402

KP = '[[keypoints]]\nat = [0, 0, 0.01]\n'


def _write(tmp_path, text, name="stick.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_definition_loads(tmp_path):
    d = load_object_def(_write(tmp_path, GOOD))
    assert d.name == "stick" and d.num_keypoints == 2


@pytest.mark.parametrize("edit, field", [
    (lambda t: 'colour = "red"\n' + t, "colour"),  # unknown field
    (lambda t: t.replace('set = "simple"', "set = 3"), "set"),  # wrong type
    (lambda t: t.replace('set = "simple"', 'set = "medium"'), "set"),
    (lambda t: t.replace('manifold = "line"', 'manifold = "blob"'), "manifold"),
    (lambda t: t.replace('symmetry = "reversible"', 'symmetry = "mirror"'), "symmetry"),
    (lambda t: t.replace("[0.1, 0.2]", "[0.2, 0.1]"), "params.length"),  # inverted range
    (lambda t: t.replace('kind = "box"', 'kind = "torus"'), "parts[0].kind"),
    (lambda t: t.replace('size = ["length", 0.02, 0.02]', 'size = ["length", 0.02]'), "parts[0].size"),
    (lambda t: t.replace('"length/2"', '"width/2"'), "keypoints[1].at[0]"),  # unknown parameter
    (lambda t: t.replace('"length/2"', '"__import__(1)"'), "keypoints[1].at[0]"),
    (lambda t: t.split("[[keypoints]]")[0], "keypoints"),  # 0 keypoints
    (lambda t: t + KP * 9, "keypoints"),  # 11 keypoints
    (lambda t: t.replace("[[parts]]", '[[parts]]\nwheels = 1'), "parts[0].wheels"),
])
def test_malformed_definition_names_field(tmp_path, edit, field):
    path = _write(tmp_path, edit(GOOD))
    with pytest.raises(DefinitionError) as e:
        load_object_def(path)
    assert e.value.field == field
    msg = str(e.value)
    assert str(path) in msg and field in msg and "\n" not in msg


def test_missing_mesh_file(tmp_path):
    text = GOOD.replace('[[parts]]\nkind = "box"\nsize = ["length", 0.02, 0.02]\n',
                        '[mesh]\npath = "nope.obj"\ncollision = "nope.obj"\n')
    with pytest.raises(DefinitionError, match="mesh.path.*not found"):
        load_object_def(_write(tmp_path, text))


def test_not_toml(tmp_path):
    with pytest.raises(DefinitionError, match="not valid TOML"):
        load_object_def(_write(tmp_path, "name = [unclosed\n"))


def test_keypoint_off_the_surface_is_refused(tmp_path):
    import numpy as np

    from graspme_bench.objects.instance import sample_instance

    d = load_object_def(_write(tmp_path, GOOD.replace('"length/2", 0, 0]', '"length/2", 0, 0.05]')))
    with pytest.raises(DefinitionError, match=r"keypoints\[1\]\.at.*from the surface"):
        sample_instance(d, np.random.default_rng(0))


def test_cli_reports_a_bad_definitions_folder_in_one_line(tmp_path):
    _write(tmp_path, GOOD.replace("[0.1, 0.2]", "[0.2, 0.1]"))
    r = CliRunner().invoke(main, ["objects", "list", "--defs", str(tmp_path)])
    assert r.exit_code == 2
    assert r.output.strip().count("\n") == 0 and "params.length" in r.output
    assert "Traceback" not in r.output


def test_duplicate_names_are_refused(tmp_path):
    _write(tmp_path, GOOD, "stick.toml")
    _write(tmp_path, GOOD, "stick2.toml")
    from graspme_bench.objects.catalog import load_catalog

    with pytest.raises(DefinitionError):
        load_catalog(tmp_path)


@pytest.mark.parametrize("expr", ["__import__('os')", "a.b", "[1][0]", "lambda: 1", "1 if 1 else 2",
                                  "open('x')", "1/0", "x" * 501])
def test_expressions_cannot_run_code(expr):
    with pytest.raises(ExpressionError):
        evaluate(expr, {"a": 1.0})


def test_expression_arithmetic():
    assert evaluate("2*r + cos(60)", {"r": 0.5}) == pytest.approx(1.5)
    assert evaluate("-length/2", {"length": 0.3}) == pytest.approx(-0.15)
    # every trigonometric function takes degrees (the definitions' unit for angles)
    assert evaluate("sin(30)", {}) == pytest.approx(0.5)
    assert evaluate("tan(45)", {}) == pytest.approx(1.0)
    assert evaluate("cos(a)", {"a": 180}) == pytest.approx(-1.0)


def test_expressions_are_made_once_and_read_the_parameters_each_time():
    assert evaluate("a*2 + sqrt(a)", {"a": 4.0}) == 10.0
    assert evaluate("a*2 + sqrt(a)", {"a": 9.0}) == 21.0  # the same expression, new values
    assert evaluate("pi", {}) == pytest.approx(3.14159265) and evaluate("pi", {"pi": 3.0}) == 3.0
    assert evaluate("+a - -a", {"a": 1.5}) == 3.0
    with pytest.raises(ExpressionError, match="unknown name 'b'"):
        evaluate("a + b", {"a": 1.0})
    with pytest.raises(ExpressionError, match="float division by zero"):
        evaluate("a / (a - a)", {"a": 1.0})
    with pytest.raises(ExpressionError, match="not finite"):
        evaluate("a ** 0.5 * 1e308 * 10", {"a": 4.0})


def test_split_specs_load_and_malformed_is_refused(tmp_path):
    for p in sorted(data_dir("splits").glob("*.toml")):
        load_split_spec(p)
    src = data_dir("splits") / "part.toml"
    bad = tmp_path / "part.toml"
    shutil.copy(src, bad)
    bad.write_text(src.read_text().replace("num_keypoints = 10", "num_keypoints = 11"))
    with pytest.raises(DefinitionError, match="num_keypoints"):
        load_split_spec(bad)


def test_split_digest_ignores_comments_and_layout(tmp_path):
    """The digest recorded in official files is taken over the parsed spec: a comment or a
    reformatted line leaves it, a changed value does not."""
    from graspme_bench.resources import data_dir
    from graspme_bench.specs import load_split_spec

    src = (data_dir("splits") / "part.toml").read_text()
    base = load_split_spec(data_dir("splits") / "part.toml").digest
    p = tmp_path / "part.toml"
    p.write_text("# a new comment\n" + src.replace("oks_sigma = 0.05", "oks_sigma   =   0.05  # sigma"))
    assert load_split_spec(p).digest == base
    p.write_text(src.replace("oks_sigma = 0.05", "oks_sigma = 0.06"))
    assert load_split_spec(p).digest != base
