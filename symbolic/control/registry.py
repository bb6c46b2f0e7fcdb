"""The registry of the observers and gain laws that control loops are built from.

Each observer and law is registered once, here; the order is the order in which their loops
are generated (and so the order of the generated files' contents). A user's observer or law
joins with ``REGISTRY.register(spec)`` (or, for a block, ``with REGISTRY.registered(spec):``).
"""

from __future__ import annotations

from itogen.symbolic.control import laws, observer_specs
from itogen.symbolic.control.control_step import CTRL_ORDER, LOOP_KEYS
from itogen.symbolic.control.loop_specs import Registry

REGISTRY = Registry(loop_keys=LOOP_KEYS, ctrl_order=CTRL_ORDER,
                    default_observer=observer_specs.CD_EKF.name)
for _spec in (observer_specs.CD_EKF, observer_specs.LOWPASS, observer_specs.KALMAN_BUCY,
              laws.THESIS, laws.LYAPUNOV, laws.FIXED, laws.WORKBOOK):
    REGISTRY.register(_spec)
