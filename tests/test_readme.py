"""README.md speaks to someone who has only this repository: it names no path outside it, and
every repository path and dotted Python name it mentions exists."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")

#: Folders of this repository a README path may start with.
TOP = ("symbolic", "runtime", "generated", "tests", "examples", ".ci")
#: Paths outside the repository the README may name, with why: the default of a setting.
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


def test_names_no_path_outside_the_repository():
    bad = []
    for span in code_spans(README) + re.findall(r"\]\(([^)]+)\)", README):   # + link targets
        for token in re.split(r"[\s,;()'\"]+", span):
            if token in ALLOWED_OUTSIDE or "://" in token:
                continue
            if re.match(r"~?/[A-Za-z_.]", token) or "../" in token:   # not the "/2" of (P + Pᵀ)/2
                bad.append(token)
    bad += re.findall(r"\.\./[\w./-]*", README)          # also in prose
    assert not bad, f"README names paths outside the repository: {sorted(set(bad))}"
    for outside in ("SPEC.md", "shared/", "000_bf9c5fb079d35977", "issue 9"):
        assert outside not in README, outside


def test_cites_the_thesis_by_author_and_title():
    assert "Neelu Nagpal" in README
    assert "Environment Force Estimation with Stochastic Noise and Control for Robotics" in \
        " ".join(README.split())


def test_paths_are_found_by_the_pattern():
    """The path pattern itself: it must find what the README's layout section names."""
    found = repo_paths(README)
    for folder in ("runtime/core/", "runtime/c/", "symbolic/", "tests/"):
        assert folder in found, (folder, sorted(found))


@pytest.mark.parametrize("path", sorted(repo_paths(README)))
def test_repository_path_exists(path):
    assert (ROOT / path).exists(), f"README names {path}, which is not in the repository"


def dotted_names(text: str) -> set[str]:
    """``symbolic.x.y`` / ``runtime.x`` names in code spans (call parentheses dropped)."""
    names = set()
    for span in code_spans(text):
        names.update(re.findall(r"(?<![\w.])((?:symbolic|runtime)(?:\.\w+)+)", span))
    return names


@pytest.mark.parametrize("name", sorted(dotted_names(README)))
def test_dotted_name_resolves(name):
    parts = name.split(".")
    for k in range(len(parts), 0, -1):       # the longest importable module, then attributes
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for attr in parts[k:]:
            assert hasattr(obj, attr), f"README names {name}: {attr!r} not found"
            obj = getattr(obj, attr)
        return
    pytest.fail(f"README names {name}, which does not import")
