"""The mutation list (tools/mutation_check.py) stays applicable: each mutation's text is found
exactly once in its module, so that a refactor cannot silently retire a check of the tests."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_mutation_applies_once():
    spec = importlib.util.spec_from_file_location("mutation_check", ROOT / "tools" / "mutation_check.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    stale = [f"{n} {what} ({file})" for n, (what, file, old, _new, _tests) in enumerate(mod.MUTATIONS, 1)
             if (ROOT / file).read_text().count(old) != 1]
    assert not stale, "mutations whose text is not found once: " + "; ".join(stale)
    assert len(mod.MUTATIONS) >= 80
