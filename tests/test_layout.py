"""The layout of ``runtime/``: a core that no capability bypasses and that imports none of them,
capabilities that do not import each other in a cycle, no module over ~400 lines, and the
public names the README uses."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

RUNTIME = Path(__file__).resolve().parents[1] / "runtime"
CAPABILITIES = ("model", "control", "sensitivity", "estimation", "bench", "report")
#: The longest a module may grow (the issue: "no module over ~400 lines").
MAX_LINES = 400


def modules() -> dict[str, Path]:
    return {".".join(("runtime",) + p.relative_to(RUNTIME).with_suffix("").parts)
            .removesuffix(".__init__"): p for p in RUNTIME.rglob("*.py")}


def imports(path: Path, *, module_level: bool) -> set[str]:
    """The ``runtime.*`` modules ``path`` imports (only at module level, or anywhere)."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if module_level else list(ast.walk(tree))
    found = set()
    for node in nodes:
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("runtime"):
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("runtime"))
    known = modules()
    return {m for m in found if m in known}


def test_module_level_imports_have_no_cycle():
    graph = {m: imports(p, module_level=True) for m, p in modules().items()}
    state: dict[str, int] = {}

    def visit(m, path):
        if state.get(m) == 1:
            raise AssertionError("import cycle: " + " → ".join(path + [m]))
        if state.get(m) == 2:
            return
        state[m] = 1
        for dep in graph.get(m, ()):
            if dep != m and not m.startswith(dep + "."):   # a package importing its own module
                visit(dep, path + [m])
        state[m] = 2

    for m in graph:
        visit(m, [])


def test_core_imports_no_capability():
    for name, path in modules().items():
        if name.startswith("runtime.core"):
            bad = {m for m in imports(path, module_level=False)
                   if m.split(".")[1] in CAPABILITIES}
            assert not bad, f"{name} imports {bad}"


@pytest.mark.parametrize("name", sorted(modules()))
def test_module_is_not_over_400_lines(name):
    lines = modules()[name].read_text().count("\n")
    assert lines <= MAX_LINES, f"{name}: {lines} lines"


def test_readme_public_names_work():
    import runtime

    assert callable(runtime.load) and runtime.GeneratedModel and runtime.LoadError
