"""How the modules read: none over ~400 lines, comments that cite what is in the repository,
and library errors that name parameters (not flags)."""

from __future__ import annotations

import ast
import json
import re

import pytest

from tests.import_graph import ROOT, modules

#: The longest a module may grow (STYLE: modules under ~400 lines).
MAX_LINES = 400
#: Where the project's Python lives: the package's folders, its tests and examples.
PYTHON = ("symbolic", "runtime", "itogen", "tests", "examples")


@pytest.mark.parametrize("path", sorted(str(p.relative_to(ROOT)) for folder in PYTHON
                                        for p in (ROOT / folder).rglob("*.py")))
def test_module_is_not_over_400_lines(path):
    lines = (ROOT / path).read_text().count("\n")
    assert lines <= MAX_LINES, f"{path}: {lines} lines"


#: A citation of a file or tracker outside the repository (the specification, an issue).
#: "SPEC" alone, as in "SPEC §1.2" or "SPEC rule" (not an attribute or a name such as
#: ``cd_ekf.SPEC`` or ``SPEC = ObserverSpec(…)``).
OUTSIDE = re.compile(r"(?<![.\w])SPEC\b(?!\s*=|\.\w|,|\)|_)|SPEC\.md|\bissue \d|\(issue \d"
                     r"|issue's")


#: Lines that keep such a citation, and why.
KEPT = {"tests/test_readme.py": '"issue 9"'}                 # the README check's list of them


@pytest.mark.parametrize("package", PYTHON)
def test_comments_cite_what_is_in_the_repository(package):
    """Comments, docstrings and report texts cite the thesis's equations, papers or a README
    section, never a file outside the repository or an issue number."""
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        name = str(path.relative_to(ROOT))
        if name == "tests/test_style.py":                   # it spells the patterns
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


#: The modules that are the command line: they speak of flags (a capability's command.py too).
CLI = ("itogen.runtime.cli", "itogen.runtime.core.campaign_args", "itogen.runtime.core.arguments")
#: A command-line flag written into a string.
FLAG = re.compile(r"(^|[\s(])--[a-z][a-z-]+")


def test_library_errors_name_parameters_not_flags():
    """Library code raises errors that speak of parameters (``{seeds}``, spelt ``--seeds`` by
    the CLI: symbolic.messages); only the CLI writes flags."""
    bad = []
    for name, path in modules().items():
        if name in CLI or name.endswith(".command"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Raise) and node.exc is not None:
                texts = [c.value for c in ast.walk(node.exc)
                         if isinstance(c, ast.Constant) and isinstance(c.value, str)]
                bad += [f"{name}:{node.lineno}: {t!r}" for t in texts if FLAG.search(t)
                        and "`itogen" not in t]
    assert not bad, "\n".join(bad)
