"""README.md and docs/*.md speak to someone who has only this repository: they name no path
outside it, every repository path, link and dotted Python name they mention exists, and the
README cites the thesis."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = {p.relative_to(ROOT).as_posix(): p.read_text(encoding="utf-8")
         for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]}
README = PAGES["README.md"]

#: Folders of this repository a page's path may start with.
TOP = ("symbolic", "runtime", "generated", "tests", "examples", "docs", "itogen", ".ci")
#: Paths outside the repository a page may name, with why: the default of a setting (and what
#: lies in it, as a command's output shows it).
ALLOWED_OUTSIDE = {"~/.cache/itogen": "the default of ITOGEN_CACHE_DIR"}


def code_spans(text: str) -> list[str]:
    """The contents of `inline code` and of ```fenced``` blocks."""
    fences = re.findall(r"```[^\n]*\n(.*?)```", text, flags=re.S)
    inline = re.findall(r"`([^`\n]+)`", re.sub(r"```.*?```", "", text, flags=re.S))
    return fences + inline


def repo_paths(text: str) -> set[str]:
    """Every ``symbolic/...``, ``runtime/...`` (etc.) path, up to a placeholder such as <model>."""
    top = "|".join(re.escape(t) for t in TOP)
    pattern = rf"(?<![\w./~-])((?:{top})/[\w./-]*)"
    return {m.rstrip(".,;:") for m in re.findall(pattern, text)}


def links(text: str) -> list[str]:
    """The targets of ``[text](target)`` links, outside fenced blocks (a pasted output's
    links are its own)."""
    return re.findall(r"\]\(([^)\s]+)\)", re.sub(r"```.*?```", "", text, flags=re.S))


def _outside(token: str) -> bool:
    if any(token == a or token.startswith(a + "/") for a in ALLOWED_OUTSIDE):
        return False
    return bool(re.match(r"~?/[A-Za-z_.]", token)) or "../" in token  # not the "/2" of (P + Pᵀ)/2


@pytest.mark.parametrize("page", sorted(PAGES))
def test_names_no_path_outside_the_repository(page):
    text = PAGES[page]
    bad = []
    for span in code_spans(text) + links(text):
        for token in re.split(r"[\s,;()'\"]+", span):
            if "://" not in token and _outside(token):
                bad.append(token)
    bad += re.findall(r"\.\./[\w./-]*", text)          # also in prose
    assert not bad, f"{page} names paths outside the repository: {sorted(set(bad))}"
    for outside in ("SPEC.md", "shared/", "000_bf9c5fb079d35977", "issue 9"):
        assert outside not in text, (page, outside)


def test_cites_the_thesis_by_author_and_title():
    assert "Neelu Nagpal" in README
    assert "Environment Force Estimation with Stochastic Noise and Control for Robotics" in \
        " ".join(README.split())


def test_paths_are_found_by_the_pattern():
    """The path pattern itself: it must find what the pages' layout table names."""
    found = set().union(*(repo_paths(text) for text in PAGES.values()))
    for folder in ("runtime/core/", "runtime/c/", "symbolic/", "tests/", "docs/model.md"):
        assert folder in found, (folder, sorted(found))


@pytest.mark.parametrize("page,path", sorted((page, path) for page, text in PAGES.items()
                                             for path in repo_paths(text)))
def test_repository_path_exists(page, path):
    assert (ROOT / path).exists(), f"{page} names {path}, which is not in the repository"


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces as hyphens."""
    text = re.sub(r"[`*]", "", heading.strip().lower())
    return re.sub(r"\s", "-", re.sub(r"[^\w\s-]", "", text))


@pytest.mark.parametrize("page", sorted(PAGES))
def test_links_resolve(page):
    """A relative link names a file of the repository, and its #anchor a heading there."""
    bad = []
    for target in links(PAGES[page]):
        if "://" in target or target.startswith("mailto:"):
            continue
        file, _, anchor = target.partition("#")
        path = (ROOT / page).parent / file if file else ROOT / page
        if not path.exists():
            bad.append(target)
            continue
        if anchor:
            heads = re.findall(r"^#+\s+(.*)$", path.read_text(encoding="utf-8"), flags=re.M)
            if anchor not in {_slug(h) for h in heads}:
                bad.append(target)
    assert not bad, f"{page} links to what is not there: {bad}"


#: A dotted name of the package's layers (call parentheses dropped), qualified or not.
DOTTED = re.compile(r"(?<![\w.])((?:itogen\.)?(?:symbolic|runtime|generated)(?:\.\w+)+)")


def dotted_names(text: str) -> set[str]:
    """``itogen.symbolic.x.y`` / ``itogen.runtime.x`` names in code spans, and bare ones."""
    names = set()
    for span in code_spans(text):
        names.update(DOTTED.findall(span))
        names.update(re.findall(r"(?<![\w.])(itogen(?:\.\w+)+)", span))
    return {n for n in names if not re.search(r"\.(py|md|toml|urdf|json|c|h|csv)$", n)}


def test_dotted_names_are_found_by_the_pattern():
    names = set().union(*(dotted_names(text) for text in PAGES.values()))
    assert "itogen.load" in names and any(n.startswith("itogen.symbolic.") for n in names)
    assert dotted_names("`runtime.load(x)`, `symbolic.kernels.kernel`") == {
        "runtime.load", "symbolic.kernels.kernel"}


@pytest.mark.parametrize("page,name", sorted((page, name) for page, text in PAGES.items()
                                             for name in dotted_names(text)))
def test_dotted_name_resolves(page, name):
    """Each dotted name imports as written: ``itogen.runtime.…``, never a bare ``runtime.…`` or
    ``symbolic.…`` (the layers install under ``itogen``, so those no longer import)."""
    assert name.startswith("itogen."), f"{page} names {name}: write itogen.{name}"
    parts = name.split(".")
    for k in range(len(parts), 0, -1):       # the longest importable module, then attributes
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for attr in parts[k:]:
            assert hasattr(obj, attr), f"{page} names {name}: {attr!r} not found"
            obj = getattr(obj, attr)
        return
    pytest.fail(f"{page} names {name}, which does not import")


# -- what the code cites of the docs -----------------------------------------------------------

#: ``README "Section"``, ``README, "Section"`` or ``docs/page.md, "Section"`` in a comment.
CITATION = re.compile(r'\b(README|docs/[\w-]+\.md),?\s+"([^"]+)"')
#: Files whose README citations name sections that moved to docs/, left to the changes under
#: way in them (the bench, the URDF reader); remove an entry once done.
PENDING = {"runtime/bench/baseline.py", "symbolic/dynamics/models/urdf.py"}


def _headings(page: str) -> set[str]:
    text = re.sub(r"```.*?```", "", PAGES[page], flags=re.S)
    return {h.replace("`", "").strip() for h in re.findall(r"^#+\s+(.*)$", text, flags=re.M)}


def test_code_cites_sections_that_exist():
    """A comment or docstring that sends the reader to a README or docs/ section names one that
    is there (the manual moved from the README into docs/)."""
    bad = []
    for folder in ("symbolic", "runtime", "itogen", "tests", "examples"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            name = path.relative_to(ROOT).as_posix()
            if name in PENDING or name == "tests/test_readme.py":
                continue
            text = re.sub(r"\s*\n\s*(?:#:?\s*)?", " ", path.read_text(encoding="utf-8"))
            for page, section in CITATION.findall(text):
                page = "README.md" if page == "README" else page
                if page not in PAGES or section not in _headings(page):
                    bad.append(f'{name}: {page}, "{section}"')
    assert not bad, "\n".join(bad)
