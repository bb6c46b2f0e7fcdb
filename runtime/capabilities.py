"""The one list of what itogen does: a row per subcommand, with its capability folder, parser,
runner, checks, report sections and docs page. The command line, ``itogen check``,
``itogen reproduce``, the README's table and the layout test all read it.

A row names its code by ``"module:function"`` strings, imported when used: the table imports
no capability, and ``itogen --help`` imports only the parsers. By convention a row's parser is
``add_<subcommand>`` and its runner ``run_<subcommand>`` in ``itogen.runtime.<name>.command``
(a hyphen in the subcommand is an underscore there). Adding a capability is its folders plus
one row here.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Capability:
    """One subcommand of ``itogen``.

    Parameters
    ----------
    name : str
        Its capability: the folder ``runtime/<name>/`` it lives in.
    subcommand : str
        ``itogen <subcommand>``.
    summary : str
        One line: ``itogen --help``'s and the README table's.
    example : str
        The command the README's table shows.
    docs : str
        Its page under ``docs/``.
    checks : str, optional
        ``"module:function"``, ``function(*, quick: bool, memo: Memo | None = None) -> [check
        callables]``: what ``itogen check`` and the report run of it, in this table's order.
        ``memo`` is the run's :class:`~runtime.core.memo.Memo`: a check that computes what a
        report section also needs (a Monte Carlo) keeps it there, and the section takes it;
        a function called without one makes its own. Checks that compute nothing shared
        take the keyword and leave it.
    report : tuple of (str, str)
        ``(label, "module:function")`` of each section it adds to ``itogen reproduce``'s
        report, ``function(report, ctx)`` with ``ctx`` the run's
        :class:`~runtime.report.context.ReportContext`, in this table's order. What the
        sections find they keep in ``ctx`` under this row's ``name``.
    """

    name: str
    subcommand: str
    summary: str
    example: str
    docs: str
    checks: str | None = None
    report: tuple[tuple[str, str], ...] = ()

    @property
    def module(self) -> str:
        """The module of its parser and runner."""
        return f"itogen.runtime.{self.name}.command"

    @property
    def parser(self) -> str:
        return f"{self.module}:add_{self.subcommand.replace('-', '_')}"

    @property
    def runner(self) -> str:
        return f"{self.module}:run_{self.subcommand.replace('-', '_')}"


def resolve(ref: str) -> Callable:
    """The function a ``"module:function"`` string names."""
    module, _, name = ref.partition(":")
    return getattr(importlib.import_module(module), name)


CAPABILITIES: tuple[Capability, ...] = (
    Capability("model", "derive", "print a robot's derived M(q) and N(q, q̇)",
               "itogen derive --urdf double_pendulum", "docs/model.md",
               checks="itogen.runtime.model.checks:foundation_checks",
               report=(("derive", "itogen.runtime.model.report:section_equations"),
                       ("m11 finding", "itogen.runtime.model.report:section_m11_finding"))),
    Capability("model", "generate", "write a robot's generated code: C, serialized Functions, "
               "manifest.json", "itogen generate --urdf ur5_robot --out my_generated",
               "docs/model.md"),
    Capability("control", "simulate", "closed-loop Monte Carlo of the stochastic control loop",
               "itogen simulate --urdf ur5_robot --law fixed", "docs/control.md",
               checks="itogen.runtime.control.checks:control_checks",
               report=(("chapter 4 control", "itogen.runtime.control.report:section_control"),)),
    Capability("control", "c-example", "write a self-contained C program that runs a "
               "generated control step", "itogen c-example --urdf ur5_robot --out ur5_c",
               "docs/control.md"),
    Capability("sensitivity", "sensitivity", "mean-square error of the loop, its terms, bounds "
               "and worst case (Ch. 5)", "itogen sensitivity --urdf ur5_robot",
               "docs/sensitivity.md",
               checks="itogen.runtime.sensitivity.checks:sensitivity_checks",
               report=(("chapter 5 sensitivity",
                        "itogen.runtime.sensitivity.report:section_sensitivity"),
                       ("chapter 5 on a URDF arm",
                        "itogen.runtime.sensitivity.report:section_sensitivity_urdf"))),
    Capability("estimation", "estimate", "a slave robot's PD gains and the random force it "
               "meets, from a master–slave record (Ch. 6)", "itogen estimate --scenario ch6",
               "docs/estimation.md",
               checks="itogen.runtime.estimation.checks:estimation_checks",
               report=(("chapter 6 estimation",
                        "itogen.runtime.estimation.report:section_estimation"),)),
    Capability("estimation", "simulate-slave", "write a simulated master–slave record",
               "itogen simulate-slave --out slave.csv", "docs/estimation.md"),
    Capability("force", "force", "an arm's external joint torque (a push, a contact) from its "
               "encoders and commanded torques", "itogen force --urdf ur5_robot --data rec.csv",
               "docs/force.md",
               report=(("force at a link", "itogen.runtime.force.report:section_force"),)),
    Capability("identification", "identify", "an arm's inertial and friction parameters from "
               "its own record, with σ, written back as a URDF",
               "itogen identify --urdf cad.urdf --data rec.csv --validate val.csv --out ident_ml",
               "docs/identification.md",
               report=(("identification", "itogen.runtime.identification.report:"
                        "section_identification"),)),
    Capability("identification", "excite", "a periodic trajectory that excites every base "
               "parameter, within the URDF's limits", "itogen excite --urdf ur5_robot "
               "--seconds 10 --out ur5_excite", "docs/identification.md"),
    Capability("bench", "bench", "how fast the generated code runs, beside its baselines",
               "itogen bench --quick", "docs/bench.md",
               report=(("performance", "itogen.runtime.bench.report:section_performance"),)),
    Capability("report", "check", "run every machine-checkable claim; exit 1 if one fails",
               "itogen check --quick", "docs/reproduce.md"),
    Capability("report", "reproduce", "run the thesis's experiments and write report.md",
               "itogen reproduce", "docs/reproduce.md"),
)


def capability_names() -> tuple[str, ...]:
    """The capability folders, in the table's order."""
    return tuple(dict.fromkeys(c.name for c in CAPABILITIES))


def check_groups(*, quick: bool = False, memo=None) -> dict[str, list]:
    """Every capability's checks by subcommand, in the table's order, each function given
    ``memo`` (a :class:`~runtime.core.memo.Memo`; None: each makes its own)."""
    return {c.subcommand: resolve(c.checks)(quick=quick, memo=memo)
            for c in CAPABILITIES if c.checks}


def report_sections() -> list[tuple[str, Callable]]:
    """Every capability's report sections as ``(label, function)``, in the table's order."""
    return [(label, resolve(ref)) for c in CAPABILITIES for label, ref in c.report]


def readme_table() -> str:
    """The README's table of commands (tests/test_readme.py keeps the README equal to it)."""
    rows = ["| command | what it does | example | read on |", "|---|---|---|---|"]
    rows += [f"| `itogen {c.subcommand}` | {c.summary} | `{c.example}` | [{c.docs}]({c.docs}) |"
             for c in CAPABILITIES]
    return "\n".join(rows)
