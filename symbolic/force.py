"""The ``force`` group: what estimates the external joint torque online, generated for every
model and compiled on first use — the EKF over [q; q̇; τ_ext]
(:mod:`symbolic.observers.force_ekf`) and the momentum observer that is its yardstick
(:mod:`symbolic.momentum`)."""

from __future__ import annotations

from itogen.symbolic.momentum import momentum, momentum_observer_step
from itogen.symbolic.observers.force_ekf import (
    NLL_CHUNK,
    force_filter_nll_function,
    force_nll_step,
    force_observer_step,
)
from itogen.symbolic.specs import mapaccum_entry


def generated(ws, *, sx_only: bool = False) -> dict[str, list]:
    """The force EKF's step, its likelihood over a chunk of samples (what the noise fit
    calls; left out when ``sx_only``), and the momentum observer."""
    entries = [force_observer_step(ws), momentum_observer_step(ws), momentum(ws)]
    if not sx_only:
        entries.append(mapaccum_entry(force_nll_step(ws), force_filter_nll_function(ws),
                                      NLL_CHUNK, accumulated=2))
    return {"force": entries}
