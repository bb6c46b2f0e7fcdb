"""τ_ext online, one sample at a time: the force EKF's step, then the fixed-lag smoother as the
filter of the state augmented by the lagged samples (Moore 1973; Särkkä 2013, §12.2), for a
controller's loop or a ROS 2 callback. It gives what ``itogen force`` writes in force.csv's
online columns, sample for sample, ``lag`` samples after each one arrives.

Numerics only: the step is the generated ``force_observer_step`` (by position, its outputs
into buffers kept between calls); the lag's recursion is a few dense products a sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.stats

from itogen.runtime.force.bands import beyond
from itogen.runtime.force.ekf import NoiseLevels, _shared, start_state, state_size


class LagBuffer:
    """The estimates of the last ``lag`` samples' ``kept`` states from the data so far,
    updated by each new sample of a filter that observes its state's first ``observed``
    entries (H = [I 0], the force EKF's encoders). Slot s holds a lagged sample's estimate
    a_s, its covariance P_s and its covariance X_s with the filter's state x_k.

    A new sample k + 1 (prediction x⁻, P⁻ by Φ_k; innovation ν, S) updates every slot as a
    Kalman update of the augmented state [x_k; a_s]:

    - Y_s = X_s Φ_kᵀ, the covariance of a_s with x_{k+1} before the update;
    - G_s = Y_s Hᵀ S⁻¹;  a_s += G_s ν;  P_s −= G_s (Y_s Hᵀ)ᵀ;  X_s = Y_s − G_s H P⁻.

    This is the RTS smoother of the record cut at k + 1 (:func:`~runtime.force.smoother.
    fixed_lag` computes them backwards), at a cost that does not grow with the record."""

    def __init__(self, m: int, observed: int, kept: slice, lag: int):
        if lag < 1:
            raise ValueError(f"a LagBuffer holds at least 1 sample, not {lag}")
        self.m, self.observed, self.kept, self.lag = m, observed, kept, lag
        r = len(range(m)[kept])
        self.a = np.zeros((lag, r))
        self.P = np.zeros((lag, r, r))
        self.X = np.zeros((lag * r, m))           # the slots' X_s stacked
        self.index = np.full(lag, -1)             # each slot's sample (−1: empty)
        self.count = 0                            # samples pushed

    def push(self, x_post, P_post, Phi=None, P_prior=None, nu=None, S=None,
             skipped: bool = False):
        """Sample ``count``'s filter estimate (x⁺, P⁺) and, from the second sample on, what
        its update used: Φ of the prediction into it, P⁻, ν and S (``skipped``: no update,
        a missing measurement). Returns (sample, a, P) of the sample ``lag`` earlier, now
        estimated from the data up to this one, or None while fewer have come."""
        if self.count:
            self._update(Phi, P_prior, nu, S, skipped)
        slot = self.count % self.lag
        out = None
        if self.index[slot] >= 0:
            out = (int(self.index[slot]), self.a[slot].copy(), self.P[slot].copy())
        r, kept = len(self.a[0]), self.kept
        self.a[slot] = x_post[kept]
        self.P[slot] = P_post[kept, kept]
        self.X[slot * r:(slot + 1) * r] = P_post[kept, :]
        self.index[slot] = self.count
        self.count += 1
        return out

    def _update(self, Phi, P_prior, nu, S, skipped: bool) -> None:
        n, r, lag = self.observed, len(self.a[0]), self.lag
        Y = self.X @ Phi.T
        if skipped:
            self.X = Y
            return
        Yh = Y[:, :n]
        G = Yh @ np.linalg.inv(S)                                         # Y Hᵀ S⁻¹
        self.a += (G @ nu).reshape(lag, r)
        Gs, Ys = G.reshape(lag, r, n), Yh.reshape(lag, r, n)
        P = self.P - Gs @ Ys.transpose(0, 2, 1)
        self.P = (P + P.transpose(0, 2, 1)) / 2
        self.X = Y - G @ P_prior[:n, :]

    def drain(self) -> list:
        """(sample, a, P) of every sample not yet returned, oldest first: the last ``lag``
        samples, each estimated from the data up to the last one (a record's end)."""
        held = [s for s in np.argsort(self.index) if self.index[s] >= 0]
        out = [(int(self.index[s]), self.a[s].copy(), self.P[s].copy()) for s in held]
        self.index[:] = -1
        return out


@dataclass(frozen=True)
class ForceEstimate:
    """τ̂_ext at time ``t`` [s] of sample ``sample`` (counted from 0), from the data up to
    t + lag: ``tau_ext`` [N·m] and its 1σ ``sigma`` (the σ band's, as in force.csv), the χ²
    statistic ``chi2`` of τ̂ against that covariance and ``contact``, the test at α. With a
    contact link: ``force`` [N] and its 1σ ``force_sigma``, the world-frame force at its
    point (τ_ext = J_cᵀ f; χ² on f)."""

    sample: int
    t: float
    tau_ext: np.ndarray
    sigma: np.ndarray
    chi2: float
    contact: bool
    force: np.ndarray | None = None
    force_sigma: np.ndarray | None = None


class _PythonEngine:
    """A sample's work from Python: the step through its fast call, the lag by
    :class:`LagBuffer` (where no C compiler is found)."""

    def __init__(self, step, shared: dict, n: int, levels: NoiseLevels, lag: int,
                 kept: slice | None = None):
        self.n, self.levels, self.lag, self._step = n, levels, lag, step
        self.m = state_size(step)
        self.kept = slice(2 * n, None) if kept is None else kept   # the unknown's estimate
        self.last_q = None                      # the filter's q̂ of the latest sample
        self._args = [np.asfortranarray(np.asarray(shared[k], float)) if k in shared else None
                      for k in step.in_names]
        self._at = {k: i for i, k in enumerate(step.in_names)}
        self._o = {k: i for i, k in enumerate(step.out_names)}
        self._outs = None                       # the step's outputs, written again each call
        self.reset()

    def reset(self) -> None:
        self._count, self._x = 0, None
        self._buffer = (LagBuffer(self.m, self.n, self.kept, self.lag)
                        if self.lag else None)

    def step(self, q, tau):
        n, args, at, o = self.n, self._args, self._at, self._o
        if self._x is None:
            self._x, P = start_state(q[None], self.levels, n, self.m)
            self._P, self._Phi = np.asfortranarray(P), None
        P_prior, Phi = self._P, self._Phi
        args[at["z"]], args[at["tau"]], args[at["x_hat"]], args[at["P"]] = q, tau, self._x, P_prior
        outs = self._outs = self._step.call(tuple(args), out=self._outs)
        x_post, P_post = outs[o["x_post"]], outs[o["P_post"]]
        self._count += 1
        self.last_q = x_post[:n].copy()
        if self._buffer is None:
            kept = self.kept
            found = (self._count - 1, x_post[kept].copy(), P_post[kept, kept].copy())
        elif Phi is None:
            found = self._buffer.push(x_post, P_post)
        else:
            found = self._buffer.push(x_post, P_post, Phi, P_prior, outs[o["nu"]],
                                      outs[o["S"]], bool(outs[o["skipped"]][0]))
        # the next step's inputs: copies, since the outputs' buffers are written again
        self._x, self._P = outs[o["x_next"]].copy(), outs[o["P_next"]].copy(order="F")
        self._Phi = outs[o["Phi"]].copy()
        return found

    def drain(self) -> list:
        held = [] if self._buffer is None else self._buffer.drain()
        self.reset()
        return held


class ForceObserver:
    """The force observer fed one sample at a time (:func:`force_observer` builds one).

    ``step(t, q, tau)`` takes the encoders q [rad] and the commanded τ [N·m] at t and returns
    the :class:`ForceEstimate` of the sample ``lag`` samples earlier (None for the first
    ``lag`` samples); ``finish()`` returns those of the last ``lag``. The filter's step is the
    one ``itogen force`` runs, at the levels, the time step, the σ band (the model-error
    ``floor``, the σ ``scale``, None: 1, and a contact link's ``torque_floor`` on τ_ext) and
    the α given, so the estimates are force.csv's online columns for the same record.

    ``engine``: ``"c"`` (runtime/c/force_stream.c: the step, or the two modes', and the lag's
    recursion in one C call a sample, which the compiled step allows; joint torques only),
    ``"python"`` (the step's fast call and :class:`LagBuffer`, or the two modes' filter), or
    ``"auto"``, C where it can be built; ``halves``: the step's update and prediction
    generated apart, which the two modes' C engine calls in its place
    (:func:`~runtime.force.imm.step_halves`). One observer per thread."""

    def __init__(self, step, *, n: int, dt: float, theta, levels: NoiseLevels, lag: int,
                 floor, alpha: float, coulomb=None, rate=None, engine: str = "auto",
                 contact=None, modes=None, dead_zone=None, scale=None, halves=None,
                 torque_floor=None):
        self.n, self.dt, self.lag = n, float(dt), int(lag)
        self.levels, self.alpha, self.contact = levels, float(alpha), contact
        k = 3 if contact is not None else n            # what the χ² test is on: f, or τ_ext
        self.floor = np.asarray(floor, float)[:k]
        self.scale = np.ones(k) if scale is None else np.asarray(scale, float)[:k]
        self._torque_floor2 = (np.zeros(n) if torque_floor is None
                               else np.asarray(torque_floor, float) ** 2)
        self.dead_zone = None if dead_zone is None else np.asarray(dead_zone, float)
        self.threshold = float(scipy.stats.chi2.ppf(1 - alpha, k))
        m = state_size(step)
        shared = _shared(levels, n, dt, theta, rate, coulomb, k=m - 2 * n,
                         extra=None if contact is None else {
                             "point": np.asarray(contact.point, float)})
        if engine not in ("auto", "c", "python"):
            raise ValueError(f"engine is auto, c or python, not {engine!r}")
        if contact is not None and engine == "c":
            raise ValueError("engine c takes the joint torques' observer only")
        self.engine = None
        kept = None if contact is None else slice(2 * n, 2 * n + 3)   # f's rows, of a link
        if contact is None and engine != "python" and hasattr(step, "address"):
            from itogen.runtime.core.compile import LoadError
            from itogen.runtime.force.stream_c import CEngine
            try:
                self._engine = CEngine(step, shared, n, levels, self.lag, self.floor,
                                       self.threshold, self.dead_zone, self.scale, modes, dt,
                                       halves)
                self.engine = "c"
            except LoadError:
                if engine == "c":
                    raise
        elif engine == "c":
            raise ValueError("engine c needs the compiled step (a C compiler)")
        if self.engine is None and modes is not None:   # two modes, from Python
            from itogen.runtime.force.imm_stream import ImmEngine

            self._engine = ImmEngine(step, n=n, lag=self.lag, kept=kept, dt=dt, theta=theta,
                                     levels=levels, modes=modes, rate=rate, coulomb=coulomb,
                                     extra=None if contact is None else {
                                         "point": np.asarray(contact.point, float)})
            self.engine = "python"
        if self.engine is None:          # the step from Python (a contact link's: f's rows)
            self._engine = _PythonEngine(step, shared, n, levels, self.lag, kept=kept)
            self.engine = "python"
        self._floor2 = np.diag(self.floor ** 2)
        self._scale2 = np.outer(self.scale, self.scale)
        self.reset()

    def reset(self) -> None:
        """Forget the samples so far: the next ``step`` is a record's first."""
        self._times: dict[int, float] = {}     # the held samples' times
        self._qs: dict[int, np.ndarray] = {}   # and, with a contact link, the filter's q̂
        self._count = 0
        self._engine.reset()

    def step(self, t: float, q, tau) -> ForceEstimate | None:
        n = self.n
        self._times[self._count] = float(t)
        self._count += 1
        found = self._engine.step(np.asarray(q, float).reshape(n),
                                  np.asarray(tau, float).reshape(n))
        if self.contact is not None:
            self._qs[self._count - 1] = self._engine.last_q
        return None if found is None else self._estimate(found)

    def finish(self) -> list[ForceEstimate]:
        """The estimates of the samples not yet returned (the last ``lag``), from the data up
        to the last sample; the observer is then ready for a new record."""
        out = [self._estimate(found) for found in self._engine.drain()]
        self.reset()
        return out

    def _estimate(self, found) -> ForceEstimate:
        force = force_sigma = None
        if len(found) == 5:                     # the C engine's: σ and χ² done
            sample, tau_ext, sigma, d, contact = found
        else:
            sample, tau_ext, cov = found
            cov = cov + self._floor2
            e = beyond(tau_ext, self.dead_zone)
            d = float(e @ np.linalg.inv(cov) @ e)
            cov, contact = cov * self._scale2, d > self.threshold     # the σ: narrowed
            sigma = np.sqrt(np.diag(cov))
            if self.contact is not None:        # f at the point: τ_ext = J_cᵀ f
                J = self.contact.jacobians(self._qs.pop(sample)[None])[0]
                force, force_sigma = tau_ext, sigma
                tau_ext = J.T @ force
                sigma = np.sqrt(np.diag(J.T @ cov @ J) + self._torque_floor2)
        return ForceEstimate(sample=sample, t=self._times.pop(sample), tau_ext=tau_ext,
                             sigma=sigma, chi2=d, contact=bool(contact), force=force,
                             force_sigma=force_sigma)


def force_observer(urdf, *, levels, lag=None, alpha=None, lock=None,
                   fix_inertia: bool = False, engine: str = "auto") -> ForceObserver:
    """A :class:`ForceObserver` of the arm ``urdf`` (a URDF file or a packaged robot's name, its
    code generated now if the cache has none; or a generated model's folder) at the ``levels``
    that ``itogen force --json`` printed for a record of it (a path, such as the force.json
    that ``--out`` writes, or the parsed dict): its estimates are force.csv's online columns of
    that record. ``lag`` (seconds, or ``"20ms"``) and ``alpha`` replace the JSON's; ``lock``,
    ``fix_inertia``: as ``--urdf`` takes them; ``engine``: as :class:`ForceObserver`. The
    levels of an ``itogen force --contact-link`` run give that link's observer (its step from
    Python; each estimate's ``force`` and ``force_sigma``, the force at its point)."""
    from pathlib import Path

    from itogen.runtime.core.loader import MANIFEST, load
    from itogen.runtime.force.levels import observer_settings, read_levels

    document = read_levels(levels)
    folder = Path(urdf)
    if not (folder / MANIFEST).is_file():
        from itogen.runtime.core.urdf import generated_for_urdf
        from itogen.runtime.robots import resolve_urdf

        folder = generated_for_urdf(resolve_urdf(str(urdf)), lock=lock,
                                    fix_inertia=fix_inertia)
    gen = load(str(folder))
    joints = list(gen.manifest.get("joint_names") or [str(j + 1) for j in range(gen.n)])
    settings = observer_settings(document, joints, lag=lag, alpha=alpha)
    link = document.get("contact_link")
    if link is None:
        from itogen.runtime.force.imm_c import step_halves

        halves = step_halves(gen, fresh=True) if settings["modes"] is not None else None
        return ForceObserver(gen.fast("force_observer_step"), n=gen.n, halves=halves,
                             theta=gen.theta_nominal, engine=engine, **settings)
    # the levels of a --contact-link run: its link's step, from Python
    from itogen.runtime.core.errors import ItogenError
    from itogen.runtime.core.urdf import contact_link_library
    from itogen.runtime.force.contact_link import ContactLink
    from itogen.runtime.robots import resolve_urdf

    if folder == Path(urdf):
        raise ItogenError.naming("{levels} are of an `itogen force --contact-link` run: give "
                                 "the arm as its URDF (its link's step is made from it), not "
                                 "a generated folder")
    source, options = resolve_urdf(str(urdf)), {"lock": lock, "fix_inertia": fix_inertia}
    contact = ContactLink(link["link"], tuple(link["point"]),
                          str(contact_link_library(source, link["link"], **options)))
    step, _ = contact.steps(0)
    return ForceObserver(step, n=gen.n, theta=gen.theta_nominal, engine=engine,
                         contact=contact, **settings)
