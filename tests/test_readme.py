"""The README's two set-up commands are the ones CI and a newcomer run."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _setup_commands():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Set up\n.*?```bash\n(.*?)```", text, re.S)
    assert block, "README needs a '## Set up' section with one bash block"
    return [line for line in block.group(1).splitlines() if line and not line.startswith("#")]


def test_readme_has_exactly_two_setup_commands():
    cmds = _setup_commands()
    assert len(cmds) == 2, cmds
    assert "pip install -e ." in cmds[0] and "graspme-bench" in cmds[0]
    assert '".[test]"' in cmds[1] and "pytest" in cmds[1]


def test_ci_runs_the_readme_test_command():
    test_cmd = _setup_commands()[1]
    ci = (ROOT / ".ci" / "run").read_text()
    assert test_cmd in ci


def test_the_readme_quotes_what_generate_says_of_the_full_split():
    """The size and time the README gives for the whole Part split are the ones `generate`
    prints before it starts (generate/request.plan), not a figure that drifts from it."""
    from graspme_bench.generate.request import plan
    from graspme_bench.specs.registry import get_split

    scenes = sum(n for _, n in get_split("part").subsets)
    size, time = re.match(r"about (.+) and (.+) on 2 core", plan(scenes, 2)).groups()
    text = " ".join((ROOT / "README.md").read_text().split())
    assert f"{scenes:,} scenes, about {size} and {time} on 2 cores" in text
