"""The package's import graph as the AST gives it: every module of symbolic/, runtime/ and
itogen/ under its installed name, what each imports (absolute or relative, at module level or
inside a function), and the circles in it."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The folders that install under ``itogen.`` and the package itself.
FOLDERS = ("symbolic", "runtime", "itogen")


def module_name(path: Path) -> str:
    """``itogen.symbolic.control.laws`` of ``symbolic/control/laws.py`` (``itogen`` for
    ``itogen/__init__.py``)."""
    parts = path.relative_to(ROOT).with_suffix("").parts
    name = ".".join(parts).removesuffix(".__init__")
    return name if parts[0] == "itogen" else f"itogen.{name}"


def modules(folders=FOLDERS) -> dict[str, Path]:
    """Every module of ``folders`` by its installed name."""
    return {module_name(p): p for folder in folders for p in sorted((ROOT / folder).rglob("*.py"))}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING"
            or isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _walk(node: ast.AST, type_hints: bool):
    """``ast.walk``, skipping the body of ``if TYPE_CHECKING:`` unless ``type_hints``."""
    yield node
    for child in ast.iter_child_nodes(node):
        if not type_hints and isinstance(child, ast.If) and _is_type_checking(child.test):
            for n in child.orelse:
                yield from _walk(n, type_hints)
        else:
            yield from _walk(child, type_hints)


def import_nodes(path: Path, *, module_level: bool = False, type_hints: bool = True):
    """The ``import`` and ``from … import`` statements of ``path``: its module level only, or
    every one (``type_hints=False`` leaves out an ``if TYPE_CHECKING:`` block, which type
    checkers read and Python never imports)."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if module_level else _walk(tree, type_hints)
    return [n for n in nodes if isinstance(n, ast.Import | ast.ImportFrom)]


def imported_names(path: Path, node: ast.Import | ast.ImportFrom) -> list[str]:
    """The dotted names one statement of ``path`` imports, a relative import resolved against
    its package: ``from .x import y`` in ``itogen.runtime.core.loader`` gives
    ``itogen.runtime.core.x`` and ``itogen.runtime.core.x.y``."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    base = node.module or ""
    if node.level:
        package = module_name(path).split(".")
        if path.name != "__init__.py":
            package = package[:-1]
        package = package[:len(package) - node.level + 1]
        base = ".".join([*package, base] if base else package)
    return [base, *(f"{base}.{a.name}" for a in node.names)]


def imports(path: Path, *, module_level: bool = False, type_hints: bool = True,
            known: dict | None = None) -> set[str]:
    """The package's modules that ``path`` imports (see :func:`import_nodes`)."""
    known = modules() if known is None else known
    return {name for node in import_nodes(path, module_level=module_level,
                                          type_hints=type_hints)
            for name in imported_names(path, node) if name in known}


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
        for d in edges.get(m, ()):
            if d == start:
                path = [m]
                while came[path[-1]] is not None:
                    path.append(came[path[-1]])
                return [*reversed(path), start]
            if d in component and d not in came:
                came[d] = m
                queue.append(d)
    raise AssertionError(f"no cycle through {start}")
