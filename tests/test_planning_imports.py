"""The planning package is a DAG: no module imports another that (transitively) imports it back.
Imports inside functions count (a function-local import that breaks a circle is still one)."""

import ast
from pathlib import Path

import deep_irl.planning
from deep_irl.testing.imports import find_cycle

PKG = Path(deep_irl.planning.__file__).parent
PREFIX = "deep_irl.planning"


def planning_graph() -> dict[str, set[str]]:
    """module -> the deep_irl.planning modules it imports, anywhere in its body."""
    mods = {f"{PREFIX}.{p.stem}" if p.stem != "__init__" else PREFIX: p for p in PKG.glob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: resolve against this package
                    base = ".".join([PREFIX] + ([base] if base else []))
                # `from pkg import mod` imports the module mod; `from mod import name`, mod.
                subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in mods]
                targets = subs if subs else [base]
            for t in targets:
                if t in mods and t != name:
                    deps.add(t)
        graph[name] = deps
    return graph


def test_the_planning_import_graph_is_acyclic():
    # The package root re-exports every public name, so it imports everything; leave it out
    # (no planning module imports it, which the next test checks).
    graph = {m: d - {PREFIX} for m, d in planning_graph().items() if m != PREFIX}
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_no_planning_module_imports_the_package_root():
    bad = [m for m, deps in planning_graph().items() if m != PREFIX and PREFIX in deps]
    assert not bad, bad


def test_the_cycle_finder_finds_cycles():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None
