"""The commands the docs show run as shown, and the README's table of commands matches the CLI.

What runs: every line that starts with ``itogen `` inside a ```sh block of README.md and
docs/*.md, as ``python -m itogen …``, in page order, in one fresh folder per page (so a command
may read what an earlier one on its page wrote). Then the page's ```python blocks, joined in
page order into one script, run in the same folder. Conventions, which the pages follow:

* **Example files.** A fenced block whose first line is ``# file: NAME`` (Python, TOML) or
  ``<!-- file: NAME -->`` (XML) is a file the page asks the reader to write: it is written into
  the page's folder before the commands run, and is not run itself.
* **Exit codes.** A command line ending in ``# exit N`` must exit with N (a refusal the page
  shows); every other command must exit 0. Any other ``# …`` on a line is a comment.
* **Quick forms.** :data:`QUICK` maps a command exactly as a page shows it to the form the
  default run uses (fewer seeds, shorter records, a smaller robot); :data:`SLOW` lists the
  commands the default run leaves out. Every command shown runs as shown in the ``slow`` test
  of its page (``python -m pytest -m slow tests/test_docs.py``); the default run keeps to about
  a minute here. A page's later command must not need what a left-out one writes.

Robots are named as a user names a packaged one (``--urdf ur5_robot``): the pages are meant to
be pasted from any folder.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = {p.relative_to(ROOT).as_posix(): p
         for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]}

#: A shown command → the form the default run uses instead (the shown form runs in the slow test).
QUICK = {
    "itogen simulate --urdf ur5_robot --law fixed":
        "itogen simulate --urdf double_pendulum --law fixed --seeds 2",
    "itogen simulate --scenario test-a":
        "itogen simulate --scenario test-a --seeds 1",
    "itogen simulate --scenario slow_wide.toml":
        "itogen simulate --scenario slow_wide.toml --seeds 1",
    "itogen simulate-slave --scenario ch6 --samples 100000 --out rec.csv":
        "itogen simulate-slave --scenario ch6 --samples 5000 --out rec.csv",
}

#: Shown commands the default run leaves out (each runs as shown in its page's slow test).
SLOW = {
    "itogen check --quick",
    "itogen generate --out my_generated",
    "itogen generate --out my_generated --check",
    "itogen check --urdf my_arm.urdf",
    "itogen simulate --urdf my_arm.urdf --law fixed",
    "itogen derive --urdf double_pendulum",
    "itogen generate --urdf double_pendulum --out my_generated",
    "itogen simulate --urdf ur5_robot --scenario contact --link wrist_3_link --out contact",
    "itogen force --urdf ur5_robot --data contact/contact.csv --link wrist_3_link --out contact",
    "itogen simulate --scenario test-b --law thesis --seeds 2",
    "itogen simulate --scenario test-a --observer kalman-bucy --seeds 2",
    "itogen simulate --scenario test-a --seeds 20 --checkpoint runs",
    "itogen simulate --scenario test-a --seeds 20 --checkpoint runs --resume",
    "itogen simulate --urdf panda_arm --law fixed --lock panda_joint7=0.5",
    "itogen c-example --urdf double_pendulum --law fixed --out pendulum_c",
    "itogen estimate --scenario ch6 --trials 20",
    "itogen estimate --urdf double_pendulum",
    "itogen force --urdf ur5_robot --data contact/contact.csv --link wrist_3_link --tune",
    "itogen sensitivity",
    "itogen sensitivity --urdf double_pendulum",
    "itogen bench --quick",
    "itogen bench",
    "itogen reproduce --quick",
    "itogen reproduce",
}

FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```[ \t]*$", re.M | re.S)
FILE_MARK = re.compile(r"^(?:#|<!--)\s*file:\s*(\S+?)\s*(?:-->)?\s*$")
EXIT_MARK = re.compile(r"#\s*exit\s+(\d+)\s*$")


@dataclass(frozen=True)
class Command:
    page: str
    line: int          # in the page, 1-based
    text: str          # as shown, without its trailing comment
    exit_code: int


def blocks(text: str):
    """``(language, body, first line number)`` of every fenced block."""
    for m in FENCE.finditer(text):
        yield m.group(1).strip(), m.group(2), text.count("\n", 0, m.start(2)) + 1


def example_files(text: str) -> dict[str, str]:
    """The page's example files: name → content (first line ``# file: NAME``)."""
    files = {}
    for _, body, _ in blocks(text):
        mark = FILE_MARK.match(body.split("\n", 1)[0])
        if mark:
            files[mark.group(1)] = body
    return files


def commands(page: str) -> list[Command]:
    """The ``itogen …`` lines of the page's sh blocks, in order."""
    out = []
    for lang, body, first in blocks(PAGES[page].read_text(encoding="utf-8")):
        if lang not in ("sh", "bash"):
            continue
        for k, line in enumerate(body.splitlines()):
            if not line.startswith("itogen "):
                continue
            code = EXIT_MARK.search(line)
            text = " ".join(shlex.split(line, comments=True))
            out.append(Command(page, first + k, text, int(code.group(1)) if code else 0))
    return out


def python_script(page: str) -> str:
    """The page's ```python blocks that are not example files, joined in order."""
    parts = [body for lang, body, _ in blocks(PAGES[page].read_text(encoding="utf-8"))
             if lang == "python" and not FILE_MARK.match(body.split("\n", 1)[0])]
    return "\n".join(parts)


def run_command(command: Command, text: str, cwd: Path) -> None:
    argv = shlex.split(text)
    assert argv[0] == "itogen"
    proc = subprocess.run([sys.executable, "-m", "itogen", *argv[1:]], capture_output=True,
                          text=True, cwd=cwd, timeout=3600)
    assert proc.returncode == command.exit_code, (
        f"{command.page}:{command.line}: `{text}` exited {proc.returncode}, the page says "
        f"{command.exit_code}\n--- stdout\n{proc.stdout[-3000:]}\n--- stderr\n"
        f"{proc.stderr[-3000:]}")


def run_page(page: str, folder: Path, *, quick: bool) -> None:
    text = PAGES[page].read_text(encoding="utf-8")
    for name, body in example_files(text).items():
        (folder / name).write_text(body, encoding="utf-8")
    for command in commands(page):
        if quick and command.text in SLOW:
            continue
        run_command(command, QUICK.get(command.text, command.text) if quick else command.text,
                    folder)
    script = python_script(page)
    if script:
        proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                              cwd=folder, timeout=1800)
        assert proc.returncode == 0, f"{page}: its Python blocks failed\n{proc.stderr[-3000:]}"


@pytest.mark.parametrize("page", sorted(PAGES))
def test_page_runs_quick(page, tmp_path):
    """The page's commands in their quick forms, the slow ones left out."""
    run_page(page, tmp_path, quick=True)


@pytest.mark.slow
@pytest.mark.parametrize("page", sorted(PAGES))
def test_page_runs_as_shown(page, tmp_path):
    """The page's commands exactly as shown."""
    run_page(page, tmp_path, quick=False)


def test_quick_and_slow_name_shown_commands():
    """The tables name only commands a page shows (a stale entry would hide a new command)."""
    shown = {c.text for page in PAGES for c in commands(page)}
    assert not (set(QUICK) | SLOW) - shown, sorted((set(QUICK) | SLOW) - shown)
    assert not set(QUICK) & SLOW, sorted(set(QUICK) & SLOW)


def test_every_page_shows_a_command():
    """Each page in docs/ shows a command a user can paste (STYLE, "Packaging and docs")."""
    bare = [page for page in PAGES if not commands(page) and not python_script(page)]
    assert not bare, bare


# -- the README's table of commands ------------------------------------------------------------

HEADER = "| command | what it does | example | read on |"


def subcommands() -> dict:
    """The CLI's subcommands and their parsers."""
    import argparse

    from itogen.runtime.arguments import build_parser

    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def capability_rows() -> list[list[str]]:
    readme = PAGES["README.md"].read_text(encoding="utf-8")
    table = readme.split("<!-- capabilities -->", 1)[1].split("<!-- /capabilities -->", 1)[0]
    lines = [line.strip() for line in table.strip().splitlines()]
    assert lines[0] == HEADER, lines[0]
    assert re.fullmatch(r"\|(\s*-+\s*\|){4}", lines[1].replace(":", "")), lines[1]
    cells = [re.split(r"(?<!\\)\|", line)[1:-1] for line in lines[2:]]
    return [[c.strip().replace("\\|", "|") for c in row] for row in cells]


def test_capability_table_has_one_row_per_subcommand():
    rows = capability_rows()
    assert all(len(row) == 4 for row in rows), rows
    names = [row[0].strip("`") for row in rows]
    assert names == list(subcommands()), (names, list(subcommands()))


def test_capability_examples_are_shown_on_their_page():
    """Each row's example is a command of its name, shown in an sh block of the page it points
    to (so it runs above), and the page exists."""
    for name, _, example, read_on in capability_rows():
        command = example.strip("`")
        assert command.startswith(f"itogen {name.strip('`')}"), (name, command)
        link = re.fullmatch(r"\[[^\]]+\]\(([^)#]+)(#[^)]*)?\)", read_on)
        assert link, read_on
        page = link.group(1)
        assert page in PAGES, page
        assert command in {c.text for c in commands(page)}, (command, page)


# -- flags -------------------------------------------------------------------------------------


def mentions(text: str) -> list[str]:
    """Inline code and sh-block lines of a page."""
    inline = re.findall(r"`([^`\n]+)`", re.sub(r"```.*?```", "", text, flags=re.S))
    lines = [line for lang, body, _ in blocks(text) if lang in ("sh", "bash")
             for line in body.splitlines()]
    return [s.replace("\\|", "|") for s in inline + lines]


@pytest.mark.parametrize("page", sorted(PAGES))
def test_flags_exist(page):
    """Every ``--flag`` a page writes after ``itogen SUBCOMMAND`` is one of that subcommand's
    options; a flag written alone is an option of some subcommand."""
    parsers = subcommands()
    options = {name: set(p._option_string_actions) for name, p in parsers.items()}
    anywhere = set().union(*options.values())
    bad = []
    for span in mentions(PAGES[page].read_text(encoding="utf-8")):
        words = span.split()
        flags = set(re.findall(r"(?<![\w-])--[a-z][a-z-]*", span))
        if words[:1] == ["itogen"] and len(words) > 1 and words[1] in options:
            bad += [f"`{span}`: {f}" for f in flags - options[words[1]]]
        elif re.fullmatch(r"--[a-z][a-z-]*(\s.*)?", span):
            bad += [f"`{span}`: {f}" for f in flags - anywhere]
    assert not bad, "\n".join(bad)
