"""The ``force`` group: what estimates the external joint torque online, generated for every
model and compiled on first use — the EKF over [q; q̇; τ_ext]
(:mod:`symbolic.observers.force_ekf`) and the momentum observer that is its yardstick
(:mod:`symbolic.momentum`)."""

from __future__ import annotations

from symbolic.momentum import momentum, momentum_observer_step
from symbolic.observers.force_ekf import force_observer_step


def generated(ws, *, sx_only: bool = False) -> dict[str, list]:
    return {"force": [force_observer_step(ws), momentum_observer_step(ws), momentum(ws)]}
