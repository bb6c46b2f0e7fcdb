"""The ``itogen`` command: its parser and runners come from the capability table
(:mod:`itogen.runtime.capabilities`); this module builds the one from it, runs the other, and
prints failures caused by user input in one line (exit 2)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from itogen.runtime.capabilities import CAPABILITIES, resolve
from itogen.runtime.core.arguments import Parser, flag
from itogen.runtime.core.errors import ItogenError

DESCRIPTION = """\
itogen — CasADi model-to-code toolchain for stochastic robot control and estimation.

The usual way in is your robot's URDF: `itogen simulate --urdf my_arm.urdf` generates its
code once (exact Jacobians, the EKF, the gain laws, C), then runs the stochastic closed loop;
`itogen force --urdf my_arm.urdf --data record.csv` estimates the external torque from your
own record. A robot can also be written as energies (--model-file). `itogen reproduce` runs
the thesis's experiments on its Phantom Omni. Each command's --help says more; docs/ has a
page per command."""


def build_parser() -> argparse.ArgumentParser:
    """``itogen`` and one subparser per row of the capability table."""
    parser = Parser(prog="itogen", description=DESCRIPTION,
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=Parser)
    for capability in CAPABILITIES:
        p = sub.add_parser(capability.subcommand, help=capability.summary,
                           description=capability.summary)
        resolve(capability.parser)(p)
    return parser


def _message(exc: Exception) -> str:
    """The error's line, parameters spelt as flags; an OS error as 'PATH: what is wrong'
    instead of '[Errno N] ...'."""
    if getattr(exc, "template", None):
        return exc.spelt(flag)
    if not (isinstance(exc, OSError) and exc.filename and exc.strerror):
        return str(exc)
    if isinstance(exc, NotADirectoryError | FileExistsError) and not Path(exc.filename).is_dir():
        return f"{exc.filename}: a file is in the way of this folder (it or a parent is a file)"
    return f"{exc.filename}: {exc.strerror.lower()}"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    runner = next(resolve(c.runner) for c in CAPABILITIES if c.subcommand == args.command)
    try:
        return runner(args)
    except BrokenPipeError:  # output piped into `head`: not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:
        # ItogenError, symbolic's ModelError (which marks itself, since symbolic must not
        # import runtime) and file-system errors are the user's to fix: one line, exit 2.
        if not (isinstance(exc, ItogenError | OSError) or getattr(exc, "user_error", False)):
            raise
        print(f"itogen: error: {_message(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("itogen: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
