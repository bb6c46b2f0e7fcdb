"""What an install of itogen puts in site-packages: one top-level package, ``itogen``, with every
subpackage and the data its commands read, which an installed copy finds without the checkout.

CI installs with ``pip install '.[test]'`` (a regular install, ``.ci/run``): there these tests
read the installed distribution's RECORD (:mod:`importlib.metadata`), the files pip actually
wrote. A developer's editable install (``pip install -e .``) writes no package files, only
setuptools' finder, whose mapping of import names to folders is what it exposes; there the
top-level test reads that mapping and the ``.pth`` file, and the test of the installed files
skips, saying why. The pyproject checks need only the source tree, so they hold in both.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path, PurePosixPath
from urllib.parse import unquote, urlparse

import pytest

ROOT = Path(__file__).resolve().parents[1]
SETUPTOOLS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
#: The folders of data that commands read (robots, generated sources, the C programs, the
#: scenarios): every file in them except the Python modules, which the packages carry.
DATA = ("runtime/robots", "runtime/c", "runtime/core/scenarios", "generated")


def installed() -> metadata.Distribution:
    """The itogen distribution that pip installed (a dist-info with a RECORD), not the
    egg-info that building leaves in a checkout."""
    for dist in metadata.distributions(name="itogen"):
        if dist.read_text("RECORD") is not None:
            return dist
    pytest.skip("itogen is not installed here (pip install . or pip install -e .)")


def editable_checkout(dist: metadata.Distribution) -> Path | None:
    """The folder an editable install points at (PEP 610's direct_url.json); None for a
    regular install."""
    info = json.loads(dist.read_text("direct_url.json") or "{}")
    if not info.get("dir_info", {}).get("editable"):
        return None
    return Path(unquote(urlparse(info["url"]).path))


def top_level(path: str) -> str | None:
    """The import name a RECORD entry installs at the top of site-packages (None for the
    dist-info and for files outside site-packages, such as the console script)."""
    first = PurePosixPath(path).parts[0]
    if first == ".." or first.endswith(".dist-info"):
        return None
    return first.removesuffix(".py")


def editable_mapping(dist: metadata.Distribution) -> dict[str, str]:
    """The import names setuptools' editable finder maps to folders (its ``MAPPING``), read
    from the finder's source without importing it."""
    finder = next(f for f in dist.files if f.name.startswith("__editable__")
                  and f.name.endswith("finder.py"))
    tree = ast.parse(Path(dist.locate_file(finder)).read_text())
    for node in tree.body:
        target = node.target if isinstance(node, ast.AnnAssign) else (
            node.targets[0] if isinstance(node, ast.Assign) else None)
        if isinstance(target, ast.Name) and target.id == "MAPPING":
            return ast.literal_eval(node.value)
    raise AssertionError(f"no MAPPING in {finder}")


def test_only_itogen_is_installed_at_the_top_of_site_packages():
    """A wheel must not put generic names such as ``runtime`` in site-packages."""
    dist = installed()
    declared = set((dist.read_text("top_level.txt") or "itogen").split())
    if editable_checkout(dist) is None:
        names = {top_level(str(f)) for f in dist.files} - {None}
    else:
        # the finder and its .pth are setuptools' own modules; what they expose is the mapping,
        # and a path line in the .pth would put the checkout's folders on sys.path as they are
        names = {name.split(".")[0] for name in editable_mapping(dist)}
        pth = next(f for f in dist.files if f.name.endswith(".pth"))
        lines = [x for x in Path(dist.locate_file(pth)).read_text().splitlines() if x.strip()]
        assert all(x.startswith("import ") for x in lines), lines
    assert names == {"itogen"} and declared == {"itogen"}, (names, declared)


def source_packages() -> set[str]:
    """Every import name a folder with an ``__init__.py`` has under its mapped folder
    (``[tool.setuptools.package-dir]``): ``itogen.runtime.core`` for ``runtime/core``."""
    found = set()
    for name, folder in SETUPTOOLS["package-dir"].items():
        for init in (ROOT / folder).rglob("__init__.py"):
            found.add(".".join((name, *init.parent.relative_to(ROOT / folder).parts)))
    return found


def test_pyproject_lists_every_package():
    """setuptools installs only the packages listed: one left out is missing from a wheel
    while the checkout still imports it."""
    listed = set(SETUPTOOLS["packages"])
    assert {"itogen.symbolic", "itogen.runtime", "itogen.runtime.robots"} <= source_packages()
    assert sorted(source_packages() - listed) == [], "not in pyproject's packages"
    assert sorted(listed - source_packages()) == [], "listed but not a package"


def data_files() -> dict[Path, str]:
    """Each data file of :data:`DATA` in the checkout, with its path in site-packages."""
    installs_as = {folder: name.replace(".", "/") for name, folder in
                   SETUPTOOLS["package-dir"].items()}
    found = {}
    for folder in DATA:
        for path in sorted((ROOT / folder).rglob("*")):
            if path.is_file() and path.suffix not in (".py", ".pyc"):
                rel = path.relative_to(ROOT)
                found[path] = "/".join((installs_as[rel.parts[0]], *rel.parts[1:]))
    return found


def package_folder(name: str) -> Path:
    """The checkout's folder of the package ``name``, by the longest mapped prefix of its name
    (``itogen.runtime.core`` → ``runtime/core``)."""
    mapped = max((key for key in SETUPTOOLS["package-dir"]
                  if name == key or name.startswith(key + ".")), key=len)
    rest = name.removeprefix(mapped).strip(".")
    return ROOT / SETUPTOOLS["package-dir"][mapped] / Path(*rest.split(".") if rest else ())


def holders(path: Path) -> list[tuple[str, Path]]:
    """Each listed package whose folder holds ``path`` (at any depth), with that folder: any of
    them may carry it, as setuptools' ``package_data`` patterns reach into subfolders."""
    return [(name, package_folder(name)) for name in SETUPTOOLS["packages"]
            if package_folder(name) in path.parents]


def test_package_data_covers_what_the_commands_read():
    """Each file of :data:`DATA` matches a ``[tool.setuptools.package-data]`` pattern of a
    package that holds it: the robots with their licences and README, the generated sources
    and manifests, the C programs, the scenarios."""
    files = data_files()
    assert {p.suffix for p in files} >= {".urdf", ".c", ".h", ".bz2", ".json", ".toml", ".txt"}
    patterns = SETUPTOOLS["package-data"]
    missed = []
    for path in files:
        if not any(path in folder.glob(p) for name, folder in holders(path)
                   for p in patterns.get(name, ())):
            missed.append(str(path.relative_to(ROOT)))
    assert not missed, "\n".join(missed)


def test_the_installed_files_hold_every_package_and_data_file():
    """In a regular install, RECORD lists each package's ``__init__.py`` and each data file."""
    dist = installed()
    if editable_checkout(dist) is not None:
        pytest.skip(f"an editable install ({editable_checkout(dist)}) serves the checkout's "
                    "files as they are: only a regular install (CI's) has files to check")
    recorded = {str(f) for f in dist.files}
    packages = {f"{name.replace('.', '/')}/__init__.py" for name in SETUPTOOLS["packages"]}
    assert sorted(packages - recorded) == [], "packages not installed"
    assert sorted(set(data_files().values()) - recorded) == [], "data files not installed"


#: Runs the report's URDF sections in their quick form and prints what they wrote.
SECTIONS = """
import json, sys
from pathlib import Path
import itogen
from itogen.runtime.force.report import section_force
from itogen.runtime.report.context import ReportContext
from itogen.runtime.sensitivity.report import section_sensitivity_urdf

class Report:
    sections = []
    def add(self, heading, body):
        self.sections.append([heading, body])

report, ctx = Report(), ReportContext(quick=True, out=Path("."))
section_sensitivity_urdf(report, ctx)
section_force(report, ctx)
json.dump({"itogen": itogen.__file__, "sections": report.sections}, sys.stdout)
"""


def test_an_installed_copy_runs_the_reports_urdf_sections(tmp_path):
    """From a folder outside the checkout and without PYTHONPATH, Python imports the installed
    itogen, whose packaged robots the sections run (their quick form, ≈ 1 min cold)."""
    dist = installed()
    checkout = editable_checkout(dist)
    if checkout is not None and checkout.resolve() != ROOT:
        pytest.skip(f"the installed itogen is an editable install of {checkout}, not of {ROOT}")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([sys.executable, "-c", SECTIONS], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout)
    if checkout is None:                    # a regular install: not the checkout's folder
        assert ROOT not in Path(out["itogen"]).resolve().parents, out["itogen"]
    headings = [heading for heading, _ in out["sections"]]
    assert headings == ["Chapter 5 on a URDF arm: double_pendulum",
                        "Environment force at a link: the double pendulum (contact scenario, "
                        "quick run)"]
    for heading, body in out["sections"]:
        assert "Not run" not in body and "*Quick run*" in body, (heading, body)


def test_an_installed_copy_has_the_robots_of_the_benchs_scaling_rows(tmp_path):
    """``itogen bench``'s scaling rows read UR5 and the Panda arm through the package (they
    needed a source checkout): from outside the checkout, each is there and is a URDF."""
    script = ("import json; from itogen.runtime.bench.scaling import URDF_ROBOTS; "
              "from itogen.runtime.robots import robot_path; from itogen.symbolic.dynamics.models."
              "urdf import read_urdf; print(json.dumps({n: [str(robot_path(n)), "
              "len(read_urdf(robot_path(n)).joints)] for n in URDF_ROBOTS}))")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    found = json.loads(proc.stdout)
    assert set(found) == {"ur5_robot", "panda_arm"}
    assert all(joints >= 6 for _, joints in found.values())
