"""The two-mode filter (:mod:`runtime.force.imm`) one sample at a time, for
:class:`~runtime.force.streaming.ForceObserver`: each sample through :class:`ImmFilter`, then
the fixed lag as ``itogen force --imm`` computes it, the backward recursion of
:func:`runtime.force.smoother.fixed_lag` over the last ``lag`` samples of the mixture's record,
so that the stream gives force.csv's online columns of the same record.

The mixture's record is not a Kalman filter's (its posterior is not the update of its
prediction), so the forward form of the lag (:class:`~runtime.force.streaming.LagBuffer`) would
not give the batch's numbers: the recursion runs back over the window at each sample, ``lag``
steps of m × m products.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from itogen.runtime.force.imm import ImmFilter
from itogen.runtime.force.smoother import rts_step


class ImmEngine:
    """A :class:`ForceObserver`'s engine for the two-mode filter (from Python): ``step(q, tau)``
    returns ``(sample, estimate, covariance)`` of the ``kept`` entries for the sample ``lag``
    earlier, or None; ``drain()`` those not yet returned; ``last_q`` the filter's q̂."""

    def __init__(self, step, *, n: int, lag: int, kept: slice | None = None, **filter_options):
        self.n, self.lag = n, lag
        self.kept = slice(2 * n, None) if kept is None else kept
        self._options, self._step = filter_options, step
        self.last_q = None
        self.reset()

    def reset(self) -> None:
        self._filter = ImmFilter(self._step, **self._options)
        # (x⁺, P⁺, x⁻, P⁻, C) of the last lag + 1 samples, C = P⁺ Φᵀ (P⁻)⁻¹ the smoother's gain,
        # in rts_step's order
        self._window: deque = deque(maxlen=self.lag + 1)
        self._count = 0

    def step(self, q, tau):
        out = self._filter.sample(q, tau)
        self.last_q = out["x_post"][:self.n].copy()
        gain = np.linalg.solve(out["P_next"], out["Phi"] @ out["P_post"]).T
        self._window.append((out["x_post"], out["P_post"], out["x_next"], out["P_next"], gain))
        self._count += 1
        if self._count <= self.lag:
            return None
        return self._back(0)

    def drain(self) -> list:
        first = 1 if self._count > self.lag else 0        # the window's oldest: returned
        out = [self._back(i) for i in range(first, len(self._window))]
        self.reset()
        return out

    def _back(self, i: int):
        """The estimate of the window's sample i from the data up to its newest: the RTS
        recursion run back from there, as :func:`fixed_lag` runs it."""
        window = self._window
        x_s, P_s = window[-1][0].copy(), window[-1][1].copy()
        for j in range(len(window) - 2, i - 1, -1):
            x_s, P_s = rts_step(*window[j], x_s, P_s)
        kept = self.kept
        return self._count - len(window) + i, x_s[kept], P_s[kept, kept]
