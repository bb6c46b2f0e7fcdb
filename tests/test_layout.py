"""The layout of the package: every import ``itogen``-qualified or relative, no import cycle,
``symbolic/`` in layers that import only downward and never ``runtime/``, a runtime that reads
only declarations from ``symbolic`` at import, and a runtime core that no capability bypasses
and that imports none of them. Imports are read with the AST: absolute and relative ones, at
module level and inside functions."""

from __future__ import annotations

import ast

import pytest

from itogen.runtime.capabilities import capability_names
from tests.import_graph import ROOT, cycles, import_nodes, imported_names, imports, modules

#: symbolic's layers, bottom to top: each imports only the ones before it and symbolic's own
#: modules (kernels, entries, messages, progress), which import no layer.
LAYERS = ("dynamics", "stochastic", "control", "sensitivity", "estimation", "identification",
          "force", "codegen")
#: runtime's capability folders (the ones runtime/core must not import), from the table.
CAPABILITIES = capability_names()
#: The names the folders had before they installed under ``itogen``.
BARE = ("symbolic", "runtime", "generated")
#: Where the project's Python lives.
PYTHON = ("symbolic", "runtime", "itogen", "tests", "examples")


def layer(module: str) -> int:
    """0 for symbolic's own modules, 1 + the index in :data:`LAYERS` for a layer's."""
    parts = module.split(".")
    return LAYERS.index(parts[2]) + 1 if len(parts) > 2 and parts[2] in LAYERS else 0


def layer_name(module: str) -> str:
    return LAYERS[layer(module) - 1] if layer(module) else "symbolic's base"


def test_every_layer_is_a_folder():
    assert sorted(p.name for p in (ROOT / "symbolic").iterdir()
                  if (p / "__init__.py").is_file()) == sorted(LAYERS)


def test_imports_of_the_package_are_itogen_qualified():
    """``import runtime`` or ``from symbolic.x import y`` would find the source folders only in
    a checkout (and a generic ``runtime`` of another project when installed)."""
    bad = []
    for folder in PYTHON:
        for path in sorted((ROOT / folder).rglob("*.py")):
            for node in import_nodes(path):
                if isinstance(node, ast.ImportFrom) and node.level:
                    continue
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [
                    node.module or ""]
                bad += [f"{path.relative_to(ROOT)}:{node.lineno}: {name}" for name in names
                        if name.split(".")[0] in BARE]
    assert not bad, "\n".join(bad)


def test_module_level_imports_have_no_cycle():
    known = modules()
    graph = {m: imports(p, module_level=True, known=known) for m, p in known.items()}
    found = cycles(graph)
    assert not found, "import cycles:\n" + "\n".join(found)


def test_imports_have_no_cycle_even_inside_functions():
    """No cycle through any import, at module level or inside a function: a cycle closed by
    an import deferred into a function still ties the modules into one (code in the wrong
    place). What ``if TYPE_CHECKING:`` imports is for type hints, never imported at run time,
    and is left out."""
    known = modules()
    graph = {m: imports(p, type_hints=False, known=known) for m, p in known.items()}
    found = cycles(graph)
    assert not found, "import cycles:\n" + "\n".join(found)


def test_symbolic_layers_import_only_downward():
    """Every import of a symbolic module, type hints included, goes to its own layer or a lower
    one: dynamics ← stochastic ← control ← sensitivity ← estimation ← force ← codegen."""
    known = modules()
    bad = []
    for name, path in modules(("symbolic",)).items():
        for dep in sorted(imports(path, known=known)):
            if dep.startswith("itogen.symbolic") and layer(dep) > layer(name):
                bad.append(f"{name} ({layer_name(name)}) imports {dep} ({layer_name(dep)})")
    assert not bad, "\n".join(bad)


def test_symbolic_never_imports_runtime():
    """symbolic → generated → runtime, never backwards."""
    known = modules()
    for name, path in modules(("symbolic",)).items():
        bad = {m for m in imports(path, known=known) if m.startswith("itogen.runtime")}
        assert not bad, f"{name} imports {bad}"


#: What runtime may import from symbolic at module level: declarations, no derivation.
DECLARATIONS = {"itogen.symbolic.control.registry", "itogen.symbolic.control.loop_specs",
                "itogen.symbolic.messages", "itogen.symbolic.sensitivity.error_dynamics.LAWS",
                "itogen.symbolic.stochastic.observers.lowpass.lowpass_coefficients"}


def test_runtime_reads_only_declarations_from_symbolic_at_import():
    """runtime's hot paths derive nothing: at module level they import the registry, specs,
    messages and named constants from symbolic; generating and cross-checking import the
    rest inside the functions that do it."""
    for name, path in modules(("runtime", "itogen")).items():
        for node in import_nodes(path, module_level=True):
            found = imported_names(path, node)
            if not found[0].startswith("itogen.symbolic"):
                continue
            names = {found[0]} if found[0] in DECLARATIONS or isinstance(node, ast.Import) \
                else set(found[1:])
            assert names <= DECLARATIONS, f"{name} imports {names - DECLARATIONS}"


def test_runtime_is_its_capability_folders_and_core():
    """runtime/ holds a folder per capability of the table, core/ for what they share, and the
    hand-written C; its top-level modules are the table and the command line."""
    folders = {p.name for p in (ROOT / "runtime").iterdir() if p.is_dir()
               and p.name != "__pycache__"}
    assert folders == {*CAPABILITIES, "core", "c", "robots"} - ({"robots"} - folders)
    assert {p.stem for p in (ROOT / "runtime").glob("*.py")} == {
        "__init__", "capabilities", "cli"}


def test_core_imports_no_capability():
    known = modules()
    for name, path in modules(("runtime",)).items():
        if name.startswith("itogen.runtime.core"):
            bad = {m for m in imports(path, known=known)
                   if m.startswith("itogen.runtime.") and m.split(".")[2] in CAPABILITIES}
            assert not bad, f"{name} imports {bad}"


def test_symbolic_has_no_module_global_mode():
    """No ``global`` statement: what a build depends on is passed (a Workspace), not set."""
    for name, path in modules(("symbolic",)).items():
        tree = ast.parse(path.read_text())
        assert not any(isinstance(n, ast.Global) for n in ast.walk(tree)), name


@pytest.mark.parametrize("source, expected", [
    ("from .loader import load", {"itogen.runtime.core.loader"}),
    ("from ..force import run", {"itogen.runtime.force", "itogen.runtime.force.run"}),
    ("from . import loader", {"itogen.runtime.core.loader"}),
])
def test_relative_imports_are_resolved(tmp_path, monkeypatch, source, expected):
    """The graph above sees a relative import as the module it names (in runtime/core/)."""
    import tests.import_graph as graph

    folder = tmp_path / "runtime" / "core"
    folder.mkdir(parents=True)
    (folder / "x.py").write_text(source + "\n")
    monkeypatch.setattr(graph, "ROOT", tmp_path)
    node = graph.import_nodes(folder / "x.py")[0]
    assert set(graph.imported_names(folder / "x.py", node)) & {
        "itogen.runtime.core.loader", "itogen.runtime.force",
        "itogen.runtime.force.run"} == expected


def test_the_public_api_imports():
    import itogen

    assert callable(itogen.load) and itogen.GeneratedModel and itogen.LoadError
