"""What the ``itogen`` subcommands' parsers share: a parser whose usage errors are one line that
points to the subcommand's help, the model options (``--model``, ``--model-file``, ``--urdf``
with ``--lock`` and ``--fix-inertia``), and how a library parameter an error names is spelt as
a flag."""

from __future__ import annotations

import argparse
import difflib

from itogen.runtime.core.errors import ItogenError


class Parser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line (exit 2), not a usage dump, pointing to
    the help of the command that was given (``itogen force --help``)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")

    def parse_args(self, args=None, namespace=None):
        """As argparse's, but an unknown option is reported by the subcommand it was given to,
        with the nearest option it knows."""
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            sub = self._subcommand(parsed)
            (sub or self).error(f"unrecognized arguments: {' '.join(extras)}"
                                + _nearest(extras, sub or self))
        return parsed

    def _subcommand(self, parsed) -> argparse.ArgumentParser | None:
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):
                return action.choices.get(getattr(parsed, action.dest, None))
        return None


def _nearest(extras: list[str], parser: argparse.ArgumentParser) -> str:
    """``; did you mean --sigma-q?`` for the first unknown option close to a known one."""
    known = [o for action in parser._actions for o in action.option_strings
             if o.startswith("--")]
    for extra in extras:
        if extra.startswith("-"):
            close = difflib.get_close_matches(extra.split("=")[0], known, n=1, cutoff=0.75)
            if close:
                return f"; did you mean {close[0]}?"
    return ""


def _lock(text: str) -> tuple[str, float | None]:
    """``JOINT`` or ``JOINT=VALUE`` of ``--lock``: the joint and its position [rad or m]."""
    name, given, value = text.partition("=")
    if not name:
        raise argparse.ArgumentTypeError(f"{text!r}: give JOINT or JOINT=VALUE")
    if not given:
        return name, None
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: VALUE must be a number [rad or m]") from None


#: What ``--urdf`` takes, for the help texts.
URDF_HELP = ("a robot's URDF file, or the name of a robot that ships with itogen (double_pendulum, "
             "panda_arm, ur5_robot); its code is generated once, on first use, into the cache")


def urdf_path(text: str) -> str:
    """``--urdf``'s value: a URDF file, or a packaged robot's name as its file
    (:func:`~runtime.robots.resolve_urdf`); neither is a usage error."""
    from itogen.runtime.robots import resolve_urdf

    try:
        return str(resolve_urdf(text))
    except ItogenError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_urdf(p, help: str = URDF_HELP) -> None:
    """``--urdf PATH`` on ``p`` (a parser or a group of exclusive options)."""
    p.add_argument("--urdf", metavar="PATH", type=urdf_path, help=help)


def add_urdf_options(p):
    """``--lock`` and ``--fix-inertia``: how the model of ``--urdf`` is made."""
    p.add_argument("--lock", metavar="JOINT[=VALUE]", action="append", type=_lock,
                   help="with --urdf: hold JOINT fixed at VALUE [rad or m] (default: the "
                        "middle of its limits, 0 if it has none); repeatable")
    p.add_argument("--fix-inertia", action="store_true",
                   help="with --urdf: repair an inertia that is not physical as MuJoCo's "
                        "balanceinertia does (its principal moments set to their mean) "
                        "instead of refusing the file")


def urdf_options(args) -> dict:
    """``lock`` and ``fix_inertia`` for :func:`~symbolic.dynamics.models.from_urdf` from the
    parsed arguments; they need ``--urdf``, and a joint is locked once."""
    locks, fix = getattr(args, "lock", None) or [], getattr(args, "fix_inertia", False)
    if (locks or fix) and not getattr(args, "urdf", None):
        raise ItogenError.naming("{lock} and {fix_inertia} apply to the model of {urdf} PATH")
    names = [name for name, _ in locks]
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        raise ItogenError.naming(f"{{lock}} names joint {twice[0]!r} twice")
    return {"lock": dict(locks) or None, "fix_inertia": fix}


def add_model_args(p, *, required: bool):
    """``--model``, ``--model-file`` or ``--urdf`` (one of them), with the URDF's options."""
    from itogen.symbolic.dynamics.models.catalogue import builtin_names

    g = p.add_mutually_exclusive_group(required=required)
    g.add_argument("--model", metavar="NAME",
                   help="built-in model: " + ", ".join(builtin_names()))
    g.add_argument("--model-file", metavar="PATH",
                   help="a Python file defining build() -> "
                        "itogen.symbolic.dynamics.lagrangian.RobotModel")
    add_urdf(g, "a fixed-base robot's URDF (revolute, continuous, prismatic, fixed and mimic "
                "joints; meshes are not read), or the name of one that ships with itogen")
    add_urdf_options(p)


#: How the CLI spells the library parameters that errors name (default: ``--name-with-dashes``).
FLAGS = {"out_root": "--out"}


def flag(parameter: str) -> str:
    """How the CLI spells a library parameter that an error names."""
    return FLAGS.get(parameter, "--" + parameter.replace("_", "-"))
