"""Which Functions are generated for a model, by group (one C file each): every layer's
``generated(ws, *, sx_only) -> {group: [Entry]}`` in :data:`GENERATORS`' order, the groups
compiled only on first use, and the manifest's ``layouts``."""

from __future__ import annotations

import casadi as ca

from itogen.symbolic.codegen.workspace import Workspace
from itogen.symbolic.control import closed_loop, energy_gain, laws, observer_specs
from itogen.symbolic.entries import Entry
from itogen.symbolic.estimation import likelihood, master_slave
from itogen.symbolic.force import force_ekf
from itogen.symbolic.identification import model as identification
from itogen.symbolic.progress import Silent, Steps
from itogen.symbolic.sensitivity import error_dynamics
from itogen.symbolic.stochastic import sde

#: Each layer's generator of its groups, in the order of the generated groups (and so of the
#: generated files' contents).
GENERATORS = (sde.generated, observer_specs.generated, laws.generated, closed_loop.generated,
              master_slave.generated, energy_gain.generated, likelihood.generated,
              error_dynamics.generated, force_ekf.generated, identification.generated)
#: The manifest's ``layouts(ws) -> dict``: what runtime needs to pack the loops' inputs and
#: read their outputs.
layouts = closed_loop.layouts


def function_groups(ws: Workspace, steps: Steps | None = None) -> dict[str, list[Entry]]:
    """The Functions generated for a workspace, by group (one C file per group), in the order
    of :data:`GENERATORS`; built once per workspace (the reverse-mode MSE gradient
    alone takes ~15 s)."""
    return ws.cached(("codegen groups",),
                     lambda: _build_groups(ws, sx_only=False, steps=steps, label="building"))


def flat_instruction_counts(ws: Workspace, steps: Steps | None = None) -> dict[str, int]:
    """``n_instructions`` of every compiled Function in its flat SX form (every kernel
    inlined), comparable across versions and models. MX Functions (maps, mapaccums,
    wrappers) are counted as they are."""
    groups = function_groups(ws)
    flat_groups = _build_groups(ws.flat_view(), sx_only=True, steps=steps,
                                label="counting instructions of")
    flat = {e.fn.name(): e.fn for entries in flat_groups.values() for e in entries}
    counts = {}
    for entries in groups.values():
        for e in entries:
            name = e.fn.name()
            if not e.compiled:
                continue
            if e.fn.is_a("SXFunction") and e.fn.find_functions():
                counts[name] = int(flat[name].n_instructions())
            else:
                counts[name] = int(e.fn.n_instructions())
    return counts


def _build_groups(ws: Workspace, *, sx_only: bool, steps: Steps | None = None,
                  label: str = "building") -> dict[str, list[Entry]]:
    """Every generator's groups, merged in order; ``sx_only`` leaves out the MX entries
    (their count needs no flat rebuild) that are slow to build. Each generator is one of
    ``steps``."""
    steps = steps or Silent()
    groups: dict[str, list[Entry]] = {}
    for generate in GENERATORS:
        steps.running(f"{label} {generate.__module__.rsplit('.', 1)[-1]}")
        for group, entries in generate(ws, sx_only=sx_only).items():
            groups.setdefault(group, []).extend(
                e if isinstance(e, Entry) else Entry(e) for e in entries)
        steps.step()
    return groups


#: Groups the loader compiles only when one of their functions is first used (their C is
#: large and a session that simulates never needs them: Panda's estimation.c alone takes
#: 47 s of its 88 s cold compile; ``force`` serves only the force estimates, and
#: ``identification`` only the regressor's callers).
LAZY_GROUPS = ("sensitivity", "sensitivity_adjoint", "estimation", "force", "identification")


def all_functions(ws: Workspace) -> dict[str, ca.Function]:
    """Every generated Function of a workspace by name (the in-memory references of the C)."""
    return {e.fn.name(): e.fn for entries in function_groups(ws).values() for e in entries}
