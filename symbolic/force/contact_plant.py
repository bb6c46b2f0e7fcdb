"""A compliant surface touched by one link: the contact scenario's plant, whose external torque
is known because it is computed.

The surface is the half-space nᵀp ≥ d (unit normal n, world axes). At the link frame's origin
p(q), moving at v = J_v q̇, the penetration is δ = d − nᵀp. The contact force is a spring–damper
along n that only pushes (Kelvin–Voigt, cut at zero so that a separating link is not pulled
back), and a regularised Coulomb friction against the tangential velocity:

.. math:: f_n = \\max(0,\\; k\\,\\delta - b\\,n^\\top v)\\,[\\delta > 0], \\qquad
          f = f_n\\, n - \\mu f_n \\frac{v_t}{\\sqrt{\\lVert v_t\\rVert^2 + v_\\varepsilon^2}}

with v_t = v − (nᵀv) n; it acts on the arm as τ_ext = J_vᵀ f. The plant step is the closed
loop's Euler–Maruyama substep (:func:`~symbolic.control.closed_loop.plant_substep`) with τ_ext added
to the held command, the contact taken at the start of each substep (explicit: stable while the
substep h is below 2/ω of the contact's stiffness and damping on the link's apparent mass).
"""

from __future__ import annotations

import casadi as ca

from itogen.symbolic.control.closed_loop import N_SUB, plant_substep
from itogen.symbolic.dynamics.models.link_kinematics import link_kinematics_function

#: The surface's parameter vector, in order: unit normal [–] (3), offset d [m], stiffness k
#: [N/m], damping b [N·s/m], friction coefficient μ [–], friction's velocity scale v_ε [m/s].
SURFACE = (("normal", 3), ("offset", 1), ("stiffness", 1), ("damping", 1), ("friction", 1),
           ("v_eps", 1))
SURFACE_SIZE = sum(size for _, size in SURFACE)


def contact_force(p, v, surface):
    """(f [N], δ [m]) of the surface (packed as :data:`SURFACE`) on a point at p moving at v."""
    n, d, k, b, mu, v_eps = (surface[0:3], surface[3], surface[4], surface[5], surface[6],
                             surface[7])
    depth = d - ca.dot(n, p)
    v_n = ca.dot(n, v)
    f_n = ca.if_else(depth > 0, ca.fmax(0, k * depth - b * v_n), 0)
    v_t = v - v_n * n
    return f_n * n - mu * f_n * v_t / ca.sqrt(ca.dot(v_t, v_t) + v_eps ** 2), depth


def contact_plant_function(ws, link: str, *, n_sub: int = N_SUB) -> ca.Function:
    """``contact_plant_step(x, tau, w, dt, sigma_w, sigma_a, theta, surface) -> (x_next,
    tau_ext, force, depth)``: one control sample of the arm with ``link`` touching the surface,
    τ held, ``w`` (n × n_sub) standard normal; ``tau_ext`` [N·m], ``force`` [N] and ``depth``
    [m] at the sample's start x (what a record of it holds at t_k). ``ws``: the workspace of
    the arm's model."""
    model, n = ws.model, ws.n
    kinematics = link_kinematics_function(model, link)
    substep = plant_substep(ws)
    x, tau = ca.SX.sym("x", 2 * n), ca.SX.sym("tau", n)
    w, dt = ca.SX.sym("w", n, n_sub), ca.SX.sym("dt")
    sigma_w, sigma_a = ca.SX.sym("sigma_w", n, n), ca.SX.sym("sigma_a")
    theta = ca.SX.sym("theta", model.param_nominal.size)
    surface = ca.SX.sym("surface", SURFACE_SIZE)

    def external(state):
        _, p, J = kinematics(state[:n])
        f, depth = contact_force(p, J[:3, :] @ state[n:], surface)
        return J[:3, :].T @ f, f, depth

    tau_ext, force, depth = external(x)
    h, state = dt / n_sub, x
    for j in range(n_sub):
        state = substep(state, tau + external(state)[0], w[:, j], h, sigma_w, sigma_a, theta)
    return ca.Function("contact_plant_step",
                       [x, tau, w, dt, sigma_w, sigma_a, theta, surface],
                       [state, tau_ext, force, depth],
                       ["x", "tau", "w", "dt", "sigma_w", "sigma_a", "theta", "surface"],
                       ["x_next", "tau_ext", "force", "depth"])
