"""The commands the docs show run as shown, and the README's table of commands matches the CLI.

What runs: every line that starts with ``itogen `` inside a ```sh block of README.md and
docs/*.md, as ``python -m itogen …``, and every ```python block, in page order, in one fresh
folder per page (so a command may read what an earlier one on its page wrote). Python blocks
with no command between them run as one script, so a later block uses an earlier one's names.
Conventions, which the pages follow:

* **Example files.** A fenced block whose first line is ``# file: NAME`` (Python, TOML) or
  ``<!-- file: NAME -->`` (XML) is a file the page asks the reader to write: it is written into
  the page's folder before the commands run, and is not run itself.
* **Exit codes.** A command line ending in ``# exit N`` must exit with N (a refusal the page
  shows); every other command must exit 0. Any other ``# …`` on a line is a comment.
* **Quick forms.** :data:`QUICK` maps a command exactly as a page shows it to the form the
  default run uses (fewer seeds, shorter records, a smaller robot); :data:`SLOW` lists the
  commands the default run leaves out, and with them the page's later Python blocks. Every
  command and block shown runs as shown in the ``slow`` test of its page
  (``python -m pytest -m slow tests/test_docs.py``); the default run keeps to about a minute
  here. A page's later command must not need what a left-out one writes.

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
    "itogen excite --urdf ur5_robot --seconds 10 --out ur5_excite":
        "itogen excite --urdf double_pendulum --seconds 2 --out ur5_excite",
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
    "itogen generate --urdf ur5_robot --out my_generated",
    "itogen simulate --urdf ur5_robot --scenario contact --link wrist_3_link --law fixed "
    "--out contact",
    "itogen force --urdf ur5_robot --data contact/contact.csv --link wrist_3_link --out contact",
    "itogen simulate --urdf panda_arm --law fixed --lock panda_joint7=0.5",
    "itogen c-example --urdf ur5_robot --out ur5_c",
    "itogen estimate --urdf double_pendulum",
    "itogen force --urdf ur5_robot --data contact/contact.csv --link wrist_3_link --tune",
    "itogen sensitivity",
    "itogen sensitivity --urdf ur5_robot",
    "itogen force --urdf ur5_robot --data rec.csv",
    "itogen force --urdf ur5_robot --data contact/contact.csv --contact-link wrist_3_link "
    "--tune",
    "itogen force --urdf ur5_robot --data contact/contact.csv --imm --tune",
    "itogen bench --quick",
    "itogen bench",
    "itogen reproduce --quick",
    "itogen reproduce",
    "itogen identify --urdf cad.urdf --data rec.csv --validate val.csv --out ident_ml",
    "itogen force --urdf ident/identified.urdf --data val.csv",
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


def steps(page: str) -> list[Command | str]:
    """The page's ``itogen …`` lines of sh blocks and its Python blocks (not example files),
    in order; consecutive Python blocks joined into one script."""
    out: list[Command | str] = []
    for lang, body, first in blocks(PAGES[page].read_text(encoding="utf-8")):
        if lang == "python" and not FILE_MARK.match(body.split("\n", 1)[0]):
            if out and isinstance(out[-1], str):
                out[-1] += "\n" + body
            else:
                out.append(body)
        if lang not in ("sh", "bash"):
            continue
        for k, line in enumerate(body.splitlines()):
            if not line.startswith("itogen "):
                continue
            code = EXIT_MARK.search(line)
            text = " ".join(shlex.split(line, comments=True))
            out.append(Command(page, first + k, text, int(code.group(1)) if code else 0))
    return out


def commands(page: str) -> list[Command]:
    """The ``itogen …`` lines of the page's sh blocks, in order."""
    return [s for s in steps(page) if isinstance(s, Command)]


def run_command(command: Command, text: str, cwd: Path) -> None:
    argv = shlex.split(text)
    assert argv[0] == "itogen"
    proc = subprocess.run([sys.executable, "-m", "itogen", *argv[1:]], capture_output=True,
                          text=True, cwd=cwd, timeout=3600)
    assert proc.returncode == command.exit_code, (
        f"{command.page}:{command.line}: `{text}` exited {proc.returncode}, the page says "
        f"{command.exit_code}\n--- stdout\n{proc.stdout[-3000:]}\n--- stderr\n"
        f"{proc.stderr[-3000:]}")


def run_script(page: str, script: str, cwd: Path) -> None:
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=cwd, timeout=1800)
    assert proc.returncode == 0, f"{page}: a Python block failed\n{proc.stderr[-3000:]}"


def run_page(page: str, folder: Path, *, quick: bool) -> None:
    text = PAGES[page].read_text(encoding="utf-8")
    for name, body in example_files(text).items():
        (folder / name).write_text(body, encoding="utf-8")
    left_out = False                 # quick: a command was left out, so what follows may lack
    for step in steps(page):         # its files: later Python blocks are left out too
        if isinstance(step, str):
            if not (quick and left_out):
                run_script(page, step, folder)
        elif quick and step.text in SLOW:
            left_out = True
        else:
            run_command(step, QUICK.get(step.text, step.text) if quick else step.text, folder)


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
    bare = [page for page in PAGES if not steps(page)]
    assert not bare, bare


# -- the README's table of commands ------------------------------------------------------------


def subcommands() -> dict:
    """The CLI's subcommands and their parsers."""
    import argparse

    from itogen.runtime.cli import build_parser

    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def readme_table() -> str:
    readme = PAGES["README.md"].read_text(encoding="utf-8")
    return readme.split("<!-- capabilities -->\n", 1)[1].split("<!-- /capabilities -->", 1)[0]


def test_readme_table_is_the_capability_tables():
    """Between its markers the README holds exactly what the capability table makes of itself,
    one row per subcommand with the columns command, what it does, example, read on."""
    from itogen.runtime.capabilities import readme_table as generated

    assert readme_table().strip() == generated(), (
        "README.md's table differs from itogen.runtime.capabilities.readme_table(); paste its "
        "output between <!-- capabilities --> and <!-- /capabilities -->")
    assert readme_table().splitlines()[0] == "| command | what it does | example | read on |"


def test_capability_examples_are_shown_on_their_page():
    """Each row's example is shown in an sh block of the page it points to, so it runs above."""
    from itogen.runtime.capabilities import CAPABILITIES

    assert [c.subcommand for c in CAPABILITIES] == list(subcommands())
    for c in CAPABILITIES:
        assert c.example.startswith(f"itogen {c.subcommand}"), c
        assert c.docs in PAGES, c.docs
        assert c.example in {s.text for s in commands(c.docs)}, (c.example, c.docs)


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


def test_the_ekf_prediction_is_described_as_the_code_declares_it():
    """The report said 'RK4 prediction' where the README said ROS2: both now read the
    schemes' descriptions declared beside EKF_SCHEMES, and the docs give each of them."""
    from itogen.symbolic.stochastic.observers.cd_ekf import EKF_SCHEME_DESCRIPTIONS

    text = " ".join((ROOT / "docs" / "control.md").read_text().split())
    for description in EKF_SCHEME_DESCRIPTIONS.values():
        assert description in text, description
