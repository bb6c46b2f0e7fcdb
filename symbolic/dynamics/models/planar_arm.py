"""Planar n-link arm with revolute joints in a vertical plane (docs/model.md, "The built-in
models").

Link i has length l_i, mass m_i, its centre of mass at l_i/2 and inertia m_i l_i²/12 about it;
q_i is measured from link i−1 (q_1 from the horizontal x axis) and gravity acts along −y.
θ = [l_1…l_n, m_1…m_n, g] and, with friction, the viscous coefficients d_1…d_n.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from itogen.symbolic.dynamics.lagrangian import ModelError, RobotModel

#: Parameters of the committed ``planar_arm_2`` model: lengths [m], masses [kg].
DEFAULT_LENGTHS = {2: (0.5, 0.4), 3: (0.5, 0.4, 0.3)}
DEFAULT_MASSES = {2: (2.0, 1.5), 3: (2.0, 1.5, 1.0)}


def _link_kinematics(m, q, qdot, lengths):
    """Absolute angles, their rates and centre-of-mass positions and velocities per link."""
    phi, phidot, com, vel = [], [], [], []
    x0 = y0 = vx0 = vy0 = 0
    for i in range(len(q)):
        phi.append(q[i] if i == 0 else phi[-1] + q[i])
        phidot.append(qdot[i] if i == 0 else phidot[-1] + qdot[i])
        c, s = m.cos(phi[i]), m.sin(phi[i])
        half = lengths[i] / 2
        com.append((x0 + half * c, y0 + half * s))
        vel.append((vx0 - half * s * phidot[i], vy0 + half * c * phidot[i]))
        x0, y0 = x0 + lengths[i] * c, y0 + lengths[i] * s
        vx0, vy0 = vx0 - lengths[i] * s * phidot[i], vy0 + lengths[i] * c * phidot[i]
    return phi, phidot, com, vel


def planar_arm(
    n: int,
    lengths: Sequence[float] | None = None,
    masses: Sequence[float] | None = None,
    g: float = 9.81,
    friction: Sequence[float] | float | None = None,
) -> RobotModel:
    """Build an n-link planar arm.

    Parameters
    ----------
    n : int
        Number of links (≥ 1).
    lengths : sequence of float, optional
        Link lengths l_i [m] (defaults for n = 2, 3 in :data:`DEFAULT_LENGTHS`).
    masses : sequence of float, optional
        Link masses m_i [kg].
    g : float
        Gravity [m/s²].
    friction : float or sequence of float, optional
        Viscous joint friction d_i [N·m·s/rad]; none when omitted.
    """
    if not isinstance(n, int | np.integer) or n < 1:
        raise ModelError(f"planar_arm: n must be a positive integer, got {n!r}")
    lengths = DEFAULT_LENGTHS.get(n) if lengths is None else tuple(lengths)
    masses = DEFAULT_MASSES.get(n) if masses is None else tuple(masses)
    if lengths is None or masses is None:
        raise ModelError(f"planar_arm: give lengths and masses for n = {n}")
    if len(lengths) != n or len(masses) != n:
        raise ModelError(f"planar_arm: need {n} lengths and {n} masses")
    if min(lengths) <= 0 or min(masses) <= 0:
        raise ModelError("planar_arm: lengths and masses must be positive")
    d = None if friction is None else np.broadcast_to(np.asarray(friction, float), (n,))

    def split(th):
        return th[:n], th[n:2 * n], th[2 * n], th[2 * n + 1:]

    def kinetic(m, q, qdot, th):
        ls, ms, _, _ = split(th)
        _, phidot, _, vel = _link_kinematics(m, q, qdot, ls)
        return sum(0.5 * ms[i] * (vel[i][0] ** 2 + vel[i][1] ** 2)
                   + 0.5 * (ms[i] * ls[i] ** 2 / 12) * phidot[i] ** 2 for i in range(n))

    def potential(m, q, th):
        ls, ms, grav, _ = split(th)
        _, _, com, _ = _link_kinematics(m, q, [0] * n, ls)
        return sum(ms[i] * grav * com[i][1] for i in range(n))

    def viscous(m, q, qdot, th):
        return [split(th)[3][i] * qdot[i] for i in range(n)]

    names = ([f"l{i + 1}" for i in range(n)] + [f"m{i + 1}" for i in range(n)] + ["g"]
             + ([] if d is None else [f"d{i + 1}" for i in range(n)]))
    nominal = list(lengths) + list(masses) + [g] + ([] if d is None else list(d))
    return RobotModel(
        name=f"planar_arm_{n}",
        n=n,
        param_names=names,
        param_nominal=nominal,
        kinetic=kinetic,
        potential=potential,
        friction=None if d is None else viscous,
        description=f"planar {n}-link arm in a vertical plane",
    )
