"""The layout shows the data flow: no module imports a layer above its own (function-local imports
count):

    mdp -> planning -> rewards -> data (data, io, envs) -> training -> eval -> export -> app

``deep_irl.files`` (atomic writes) sits below every layer; ``deep_irl.testing`` and
``deep_irl.plotting`` are helpers for tests and scripts that no layer imports; the package root
only forwards ``train`` and ``load_reward_model`` (lazily), and no module imports it.
"""

import ast
from pathlib import Path

import deep_irl
from deep_irl.testing.imports import find_cycle

ROOT = Path(deep_irl.__file__).parent
LAYERS = [
    ("files", "errors"),
    "mdp",
    "planning",
    "rewards",
    ("data", "io", "envs"),
    "training",
    "eval",
    "export",
    "app",
]
HELPERS = {"testing", "plotting", "__main__"}


def layer_of(module: str) -> int | None:
    parts = module.split(".")
    if len(parts) < 2 or parts[1] in HELPERS:
        return None
    for i, names in enumerate(LAYERS):
        if parts[1] in ((names,) if isinstance(names, str) else names):
            return i
    raise AssertionError(f"{module}: not in any layer; add it to LAYERS in this test")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports() -> dict[str, set[str]]:
    """module -> the deep_irl modules it imports, anywhere in its body."""
    mods = {module_name(p): p for p in ROOT.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        deps: set[str] = set()
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(
                        package.split(".")[: len(package.split(".")) - node.level + 1]
                        + ([base] if base else [])
                    )
                # `from pkg import mod` imports the module mod (not the package's other
                # re-exports); `from mod import name` imports mod.
                subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in mods]
                targets = subs + ([base] if len(subs) < len(node.names) else [])
            for t in targets:
                if t.startswith("deep_irl"):
                    while t not in mods and "." in t:  # `from pkg import name` names no module
                        t = t.rsplit(".", 1)[0]
                    if t in mods and t != name:
                        deps.add(t)
        graph[name] = deps
    return graph


def test_no_module_imports_a_layer_above_it():
    bad = []
    for m, deps in imports().items():
        if m == "deep_irl":
            continue  # the root forwards two calls lazily
        lm = layer_of(m)
        for d in deps:
            if d == "deep_irl":
                bad.append(f"{m} imports the package root")
                continue
            ld = layer_of(d)
            if ld is None:
                if d.split(".")[1] in ("testing", "plotting") and lm is not None:
                    bad.append(f"{m} imports the helper {d}")
                continue
            if lm is not None and ld > lm:
                bad.append(f"{m} ({LAYERS[lm]}) imports {d} ({LAYERS[ld]})")
    assert not bad, "\n".join(sorted(bad))


def test_no_import_cycles_in_the_package():
    """No module reaches itself through imports (function-local imports count), anywhere in
    deep_irl. A package's ``__init__`` re-exports its modules; a module that imports a name
    from its own package's root instead of from the defining module closes a circle."""
    cycle = find_cycle(imports())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_only_the_app_layer_knows_hydra():
    """Library layers take plain arguments: Hydra is imported by deep_irl.app alone."""
    offenders = []
    for p in ROOT.rglob("*.py"):
        m = module_name(p)
        if m.startswith(("deep_irl.app", "deep_irl.testing")):
            continue
        for node in ast.walk(ast.parse(p.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            if any(n == "hydra" or n.startswith("hydra.") for n in names):
                offenders.append(m)
    assert not offenders, offenders
