"""``itogen identify`` (a robot's parameters from its own record) and ``itogen excite`` (the
trajectory to record for it). The parsers import nothing heavy: ``itogen --help`` reads them."""

from __future__ import annotations


def add_identify(p) -> None:
    from itogen.runtime.identification.identify_cli import add_arguments

    add_arguments(p)


def run_identify(args) -> int:
    from itogen.runtime.identification.identify_cli import run

    return run(args)


def add_excite(p) -> None:
    from itogen.runtime.identification.excite import add_arguments

    add_arguments(p)


def run_excite(args) -> int:
    from itogen.runtime.identification.excite import run

    return run(args)
