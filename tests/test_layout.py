"""The layout of ``symbolic/`` and ``runtime/``: no import cycles, ``symbolic`` never importing
``runtime``, no module-global mode in ``symbolic``, a runtime core that no capability bypasses
and that imports none of them, no module over ~400 lines, comments that cite what is in the
repository, library errors that name parameters (not flags), and the README's public names."""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUNTIME = ROOT / "runtime"
PACKAGES = ("symbolic", "runtime")
#: The import name the folders install under.
PREFIX = "itogen."
CAPABILITIES = ("model", "control", "sensitivity", "estimation", "bench", "report")
#: The longest a module may grow (STYLE: modules under ~400 lines).
MAX_LINES = 400


def modules(packages=PACKAGES) -> dict[str, Path]:
    return {PREFIX + ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"):
            p for package in packages for p in (ROOT / package).rglob("*.py")}


def imports(path: Path, *, module_level: bool, type_hints: bool = True) -> set[str]:
    """The ``symbolic.*`` and ``runtime.*`` modules ``path`` imports (only at module level, or
    anywhere; ``type_hints=False`` leaves out what an ``if TYPE_CHECKING:`` block imports, which
    is read by type checkers and never imported at run time)."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if module_level else list(_walk(tree, type_hints))
    found = set()
    for node in nodes:
        ours = tuple(PREFIX + p for p in PACKAGES)
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith(ours):
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names
                         if a.name.startswith(tuple(PREFIX + p for p in PACKAGES)))
    known = modules()
    return {m for m in found if m in known}


def _walk(node: ast.AST, type_hints: bool):
    """``ast.walk``, skipping the body of ``if TYPE_CHECKING:`` unless ``type_hints``."""
    yield node
    for child in ast.iter_child_nodes(node):
        if not type_hints and isinstance(child, ast.If) and _is_type_checking(child.test):
            for n in child.orelse:
                yield from _walk(n, type_hints)
        else:
            yield from _walk(child, type_hints)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING"
            or isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def cycles(graph: dict[str, set[str]]) -> list[str]:
    """Every strongly connected component of ``graph`` with more than one module, each as one
    of its cycles (``a → b → … → a``) and, when there are more, the component's other modules.
    A module importing a package it is in is no edge: Python imports the package first."""
    edges = {m: sorted(d for d in deps if d != m and not m.startswith(d + "."))
             for m, deps in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    components = []

    def connect(m):                                     # Tarjan's algorithm
        index[m] = low[m] = len(index)
        stack.append(m)
        for d in edges.get(m, ()):
            if d not in index:
                connect(d)
                low[m] = min(low[m], low[d])
            elif d in stack:
                low[m] = min(low[m], index[d])
        if low[m] == index[m]:
            component = []
            while True:
                component.append(stack.pop())
                if component[-1] == m:
                    break
            components.append(set(component))

    for m in sorted(edges):
        if m not in index:
            connect(m)
    found = []
    for c in sorted((c for c in components if len(c) > 1), key=min):
        cycle = _cycle_in(min(c), c, edges)
        others = sorted(c - set(cycle))
        found.append(" → ".join(cycle) + (f" (and {', '.join(others)}, in one circle with them)"
                                          if others else ""))
    return found


def _cycle_in(start: str, component: set[str], edges: dict[str, list[str]]) -> list[str]:
    """The shortest cycle from ``start`` back to it inside ``component`` (breadth first)."""
    came = {start: None}
    queue = [start]
    for m in queue:
        for d in edges[m]:
            if d == start:
                path = [m]
                while came[path[-1]] is not None:
                    path.append(came[path[-1]])
                return [*reversed(path), start]
            if d in component and d not in came:
                came[d] = m
                queue.append(d)
    raise AssertionError(f"no cycle through {start}")


def test_module_level_imports_have_no_cycle():
    graph = {m: imports(p, module_level=True) for m, p in modules().items()}
    found = cycles(graph)
    assert not found, "import cycles:\n" + "\n".join(found)


def test_imports_have_no_cycle_even_inside_functions():
    """No cycle through any import, at module level or inside a function: a cycle closed by
    an import deferred into a function still ties the modules into one (code in the wrong
    place). What ``if TYPE_CHECKING:`` imports is for type hints, never imported at run time,
    and is left out."""
    graph = {m: imports(p, module_level=False, type_hints=False) for m, p in modules().items()}
    found = cycles(graph)
    assert not found, "import cycles:\n" + "\n".join(found)


def test_symbolic_never_imports_runtime():
    """symbolic → generated → runtime, never backwards."""
    for name, path in modules(("symbolic",)).items():
        bad = {m for m in imports(path, module_level=False) if m.startswith("itogen.runtime")}
        assert not bad, f"{name} imports {bad}"


#: What runtime may import from symbolic at module level: declarations, no derivation.
DECLARATIONS = {"itogen.symbolic.registry", "itogen.symbolic.specs", "itogen.symbolic.messages",
                "itogen.symbolic.error_dynamics.LAWS",
                "itogen.symbolic.observers.lowpass.lowpass_coefficients"}


def test_runtime_reads_only_declarations_from_symbolic_at_import():
    """runtime's hot paths derive nothing: at module level they import the registry, specs,
    messages and named constants from symbolic; generating and cross-checking import the
    rest inside the functions that do it."""
    for name, path in modules(("runtime",)).items():
        for node in ast.parse(path.read_text()).body:
            module = node.module or "" if isinstance(node, ast.ImportFrom) else ""
            if isinstance(node, ast.ImportFrom) and module.startswith("itogen.symbolic"):
                names = {node.module} if node.module in DECLARATIONS else {
                    f"{node.module}.{a.name}" for a in node.names}
                assert names <= DECLARATIONS, f"{name} imports {names - DECLARATIONS}"
            elif isinstance(node, ast.Import):
                assert not any(a.name.startswith("itogen.symbolic") for a in node.names), name


def test_symbolic_has_no_module_global_mode():
    """No ``global`` statement: what a build depends on is passed (a Workspace), not set."""
    for name, path in modules(("symbolic",)).items():
        tree = ast.parse(path.read_text())
        assert not any(isinstance(n, ast.Global) for n in ast.walk(tree)), name


def test_core_imports_no_capability():
    for name, path in modules(("runtime",)).items():
        if name.startswith("itogen.runtime.core"):
            bad = {m for m in imports(path, module_level=False)
                   if m.startswith("itogen.runtime.") and m.split(".")[2] in CAPABILITIES}
            assert not bad, f"{name} imports {bad}"


@pytest.mark.parametrize("name", sorted(modules()))
def test_module_is_not_over_400_lines(name):
    lines = modules()[name].read_text().count("\n")
    assert lines <= MAX_LINES, f"{name}: {lines} lines"


#: A citation of a file or tracker outside the repository (the specification, an issue).
#: "SPEC" alone, as in "SPEC §1.2" or "SPEC rule" (not an attribute or a name such as
#: ``cd_ekf.SPEC`` or ``SPEC = ObserverSpec(…)``).
OUTSIDE = re.compile(r"(?<![.\w])SPEC\b(?!\s*=|\.\w|,|\)|_)|SPEC\.md|\bissue \d|\(issue \d"
                     r"|issue's")


#: Lines that keep such a citation, and why.
KEPT = {"tests/test_readme.py": '"issue 9"'}                 # the README check's list of them


@pytest.mark.parametrize("package", [*PACKAGES, "tests"])
def test_comments_cite_what_is_in_the_repository(package):
    """Comments, docstrings and report texts cite the thesis's equations, papers or a README
    section, never a file outside the repository or an issue number."""
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        name = str(path.relative_to(ROOT))
        if name == "tests/test_layout.py":                  # it spells the patterns
            continue
        for k, line in enumerate(path.read_text().splitlines(), 1):
            if OUTSIDE.search(line) and KEPT.get(name, "\0") not in line:
                bad.append(f"{name}:{k}: {line.strip()}")
    assert not bad, "\n".join(bad)


def test_generated_descriptions_cite_what_is_in_the_repository():
    """What ``derive`` prints as its header and the report quotes: each committed model's
    description (planar_arm's said "(SPEC §1.2)")."""
    for manifest in sorted((ROOT / "generated").glob("*/manifest.json")):
        description = json.loads(manifest.read_text())["description"]
        assert not OUTSIDE.search(description), (manifest, description)


#: A command-line flag written into a string.
FLAG = re.compile(r"(^|[\s(])--[a-z][a-z-]+")


def test_library_errors_name_parameters_not_flags():
    """Library code raises errors that speak of parameters (``{seeds}``, spelt ``--seeds`` by
    the CLI: symbolic.messages); only the CLI writes flags."""
    bad = []
    for name, path in modules().items():
        if name in ("itogen.runtime.cli", "itogen.runtime.core.campaign_args"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Raise) and node.exc is not None:
                texts = [c.value for c in ast.walk(node.exc)
                         if isinstance(c, ast.Constant) and isinstance(c.value, str)]
                bad += [f"{name}:{node.lineno}: {t!r}" for t in texts if FLAG.search(t)
                        and "`itogen" not in t]
    assert not bad, "\n".join(bad)


def test_readme_public_names_work():
    import itogen.runtime

    assert callable(itogen.load) and itogen.GeneratedModel and itogen.LoadError
