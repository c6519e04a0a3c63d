"""The package's shape: no import cycles between its modules (counting imports inside
functions too: a cycle hidden in a function is still a knot), and the generation side in the
order the docs give (run, lock and verify depend on the worker and the layout, not on each other)."""

import ast
from pathlib import Path

import graspme_bench

ROOT = Path(graspme_bench.__file__).parent


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        parts = p.relative_to(ROOT.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the graspme_bench modules it imports (anywhere in it). `from pkg import name`
    counts as importing pkg.name when that is a module, else pkg. The root package (the version
    and the lazy public API) is left out: every module may read the version."""
    mods = _modules()
    graph = {m: set() for m in mods}
    for m, path in mods.items():
        pkg = m if path.name == "__init__.py" else m.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from the package, level - 1 packages up
                    up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            graph[m] |= {t for t in targets if t in mods and t not in ("graspme_bench", m)}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for d in sorted(graph[n]):
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state and (found := visit(d)):
                return found
        state[n] = 2
        stack.pop()
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n)):
            return found
    return None


def test_no_import_cycles():
    cycle = _cycle(import_graph())
    assert cycle is None, " -> ".join(cycle)


def test_the_cycle_check_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_generate_lock_and_verify_do_not_depend_on_each_other():
    g = import_graph()
    sides = ["graspme_bench.generate.run", "graspme_bench.generate.lock", "graspme_bench.generate.verify"]
    for a in sides:
        assert not (g[a] & (set(sides) | {"graspme_bench.generate"})), (a, g[a])
        assert {"graspme_bench.generate.worker", "graspme_bench.generate.executors"} & g[a]
        assert "graspme_bench.dataset.layout" in g[a]


def test_library_modules_do_not_import_the_cli():
    g = import_graph()
    assert [m for m, deps in g.items() if "graspme_bench.cli" in deps and m != "graspme_bench.__main__"] == []
