"""The registry of what the toolchain generates: the observers and gain laws that control loops
are built from, and each capability's generator of its groups.

Each observer and law is registered once, here; the order is the order in which their loops
are generated (and so the order of the generated files' contents). A user's observer or law
joins with ``REGISTRY.register(spec)`` (or, for a block, ``with REGISTRY.registered(spec):``).
"""

from __future__ import annotations

from itogen.symbolic import (
    closed_loop,
    control,
    error_dynamics,
    force,
    gain_law,
    laws,
    likelihood,
    master_slave,
    observers,
    sde,
)
from itogen.symbolic.observers import cd_ekf, kalman_bucy, lowpass
from itogen.symbolic.specs import Registry

REGISTRY = Registry(
    loop_keys=control.LOOP_KEYS, ctrl_order=control.CTRL_ORDER,
    generators=(sde.generated, observers.generated, laws.generated, closed_loop.generated,
                master_slave.generated, gain_law.generated, likelihood.generated,
                error_dynamics.generated, force.generated),
    layouts=closed_loop.layouts, default_observer=cd_ekf.SPEC.name)
for _spec in (cd_ekf.SPEC, lowpass.SPEC, kalman_bucy.SPEC,
              laws.THESIS, laws.LYAPUNOV, laws.FIXED, laws.WORKBOOK):
    REGISTRY.register(_spec)
