"""Stochastic robot model: drift psi, its exact Jacobian psi_jac and noise map G (thesis §3.2).

.. math:: dq = \\dot q\\,dt, \\quad d\\dot q = M^{-1}(\\tau - N)\\,dt
          + M^{-1}\\Sigma_w\\,dB

psi, psi_jac and G are kernels (:mod:`symbolic.kernels`): each is one flat SX expression in
itself, and every composite that needs the dynamics calls them.
"""

from __future__ import annotations

import casadi as ca

from itogen.symbolic import kernels
from itogen.symbolic.dynamics.linalg import spd_solve


def _flat(ws, name):
    return ws.flat_view().function(name)


def forward_dynamics(ws, q, qdot, tau, theta, *, articulated: bool = True):
    """F = M⁻¹(τ − N) [rad/s²] as a flat SX expression (eq. 3.1): the model's own forward
    dynamics where it has one (a URDF's articulated-body algorithm: Panda 2 067 SX instructions
    against 2 380 by LDLᵀ with CRBA's M), else (or without ``articulated``) by LDLᵀ with M,
    not an inverse."""
    if articulated and ws.model.forward_dynamics is not None:
        return ws.model.forward_dynamics(q, qdot, tau, theta)
    M = _flat(ws, "M")(q, theta)
    N = _flat(ws, "N")(q, qdot, theta)
    return spd_solve(M, tau - N)


def psi_expression(ws, *, articulated: bool | None = None):
    """Symbols ``(x, tau, theta)`` and ``psi = [qdot; F]`` (eq. 3.3); ``articulated``: as
    :func:`forward_dynamics` takes it, or None: whichever of the two has fewer SX instructions
    (psi of the Panda: 2 067 by the articulated-body algorithm, 2 380 by LDLᵀ; of the Allegro
    hand, four short chains whose M is block-diagonal: 3 960 and 3 794)."""
    n = ws.n
    x = ca.SX.sym("x", 2 * n)
    tau = ca.SX.sym("tau", n)
    theta = ca.SX.sym("theta", ws.n_theta)
    q, qdot = x[:n], x[n:]
    if articulated is None and ws.model.forward_dynamics is not None:
        options = [forward_dynamics(ws, q, qdot, tau, theta, articulated=art)
                   for art in (True, False)]
        F = min(options, key=lambda F: ca.Function(
            "F", [x, tau, theta], [F], {"cse": True}).n_instructions())
    else:
        F = forward_dynamics(ws, q, qdot, tau, theta, articulated=bool(articulated))
    return x, tau, theta, ca.vertcat(qdot, F)


def psi_function(ws) -> ca.Function:
    """``psi(x, tau, theta) -> psi``: the drift of the state x = [q; qdot] (eq. 3.3)."""
    x, tau, theta, psi = psi_expression(ws)
    return kernels.function(ws, "psi", [x, tau, theta], [psi], ["x", "tau", "theta"], ["psi"])


def psi_jac_function(ws) -> ca.Function:
    r"""``psi_jac(x, tau, theta) -> psi_jac`` = ∂psi/∂x, exact by CasADi (eq. 3.7).

    With the model's inverse dynamics ID(q, q̇, q̈) (URDF models: RNEA), the lower rows come
    from differentiating ID instead of M⁻¹(τ − N) — no derivative of CRBA or of the solve:

    .. math:: \frac{\partial F}{\partial x} = -M^{-1}
              \frac{\partial\, ID(q, \dot q, \ddot q)}{\partial x}\Big|_{\ddot q = F}

    (Panda, before the block transforms: 17.3 k instead of 26.5 k SX instructions, equal to
    1.4e-15.) F here is the LDLᵀ solve with M, whose factor the −M⁻¹ solve shares (with F by
    the articulated-body algorithm the Panda's psi_jac takes 13 563 instructions, not 12 958).
    """
    x, tau, theta, psi = psi_expression(ws, articulated=False)
    model = ws.model
    if model.inverse_dynamics is None:
        jac = ca.jacobian(psi, x)
    else:
        n = model.n
        a = ca.SX.sym("qddot", n)
        ID = model.inverse_dynamics(x[:n], x[n:], a, theta)
        J = ca.Function("id_jac", [x, a, theta], [ca.jacobian(ID, x)])(x, psi[n:], theta)
        M = _flat(ws, "M")(x[:n], theta)
        jac = ca.vertcat(ca.horzcat(ca.SX(n, n), ca.SX.eye(n)), -spd_solve(M, J))
    # The solve's entries that are 0 by the tree's structure (a finger's torques do not move
    # another finger) are constants 0, not computed: drop them from the sparsity (Panda: 98
    # stored entries, not 154).
    return kernels.function(ws, "psi_jac", [x, tau, theta], [ca.sparsify(jac)],
                            ["x", "tau", "theta"], ["psi_jac"], dense=False)


#: The Functions of the generated ``dynamics`` group, in order: the robot's own
#: (:meth:`~symbolic.dynamics.lagrangian.RobotModel.function_builders`) and the SDE's
#: (:data:`BUILDERS`).
DYNAMICS = ("M", "N", "energy", "C", "psi", "psi_jac", "G", "friction_jac", "psi_implicit")


def generated(ws, *, sx_only: bool = False) -> dict[str, list]:
    """The ``dynamics`` group: the model's own Functions and the SDE's (:data:`DYNAMICS`)."""
    return {"dynamics": [ws.function(name) for name in DYNAMICS]}


def psi_implicit_function(ws) -> ca.Function:
    r"""``psi_implicit(x, tau, h, theta) -> psi_h``: the drift of a step of length h [s] that
    takes the friction at its end (linearly implicit, backward Euler in the friction):

    .. math:: \dot q^+ = \dot q + h\,(M + h D)^{-1}(	au - N(q, \dot q)),\quad
              D = \partial N_{
m friction}/\partial\dot q

    so ``x + h psi_h`` is stable for any damping time constant M⁻¹D (a URDF's light, damped
    wrist: 1.5e4 s⁻¹ and more), and equals the explicit step ``x + h psi`` when the model has no
    friction (D is then structurally zero: the same expression).
    """
    n = ws.n
    x, tau = ca.SX.sym("x", 2 * n), ca.SX.sym("tau", n)
    h, theta = ca.SX.sym("h"), ca.SX.sym("theta", ws.n_theta)
    q, qdot = x[:n], x[n:]
    M = _flat(ws, "M")(q, theta)
    D = _flat(ws, "friction_jac")(q, qdot, theta)
    N = _flat(ws, "N")(q, qdot, theta)
    psi_h = ca.vertcat(qdot, spd_solve(M + h * D, tau - N))
    return kernels.function(ws, "psi_implicit", [x, tau, h, theta], [psi_h],
                            ["x", "tau", "h", "theta"], ["psi_h"])


def inverse_dynamics_jacobian(ws, x, a, theta):
    """∂(M(q)a + N(q, q̇))/∂x at fixed a, and M(q). psi(x, ID(x, a)) = a for every x, so
    ∂ID/∂x = −M ∂psi/∂x at τ = ID(x, a): one psi_jac call, no derivative code of its own
    (a Jacobian of the expression is 3 × psi_jac's C, and its adjoint 3 × more)."""
    n = ws.n
    M = ws.function("M")(x[:n], theta)
    tau = M @ a + ws.function("N")(x[:n], x[n:], theta)
    return -M @ ws.function("psi_jac")(x, tau, theta)[n:, :], M


def friction_rate(ws, x, a, theta):
    """∂(D(q, q̇) a)/∂x at fixed a, D = friction_jac: structurally zero for a linear damping
    (D constant). ``x`` is a symbol."""
    n = ws.n
    D = _flat(ws, "friction_jac")(x[:n], x[n:], theta)
    if D.nnz() == 0:
        return ca.SX(n, 2 * n)
    a_held = ca.SX.sym("a_held", n)
    return ca.substitute(ca.jacobian(D @ a_held, x), a_held, a)


def noise_map(ws, q, sigma_w, sigma_a, theta):
    """M(q)⁻¹Σ_w + σ_a I (n × n): q̈'s noise map, from the torque noise Σ_w dB and the
    acceleration noise σ_a dB [rad·s^-1.5] (every joint's, whatever its inertia)."""
    return ws.function("G")(q, sigma_w, theta) + sigma_a * ca.SX.eye(ws.n)


def drift_jacobian(ws, x, tau, theta):
    """psi_jac at (x, τ) as [[0, I], [∂F/∂q, ∂F/∂q̇]] with the constant upper blocks explicit,
    so that products with it skip them although the lower rows come from a call node."""
    n = ws.n
    lower = ws.function("psi_jac")(x, tau, theta)[n:, :]
    return ca.vertcat(ca.horzcat(ca.SX.zeros(n, n), ca.SX.eye(n)), lower)


def G_function(ws) -> ca.Function:
    """``G(q, sigma_w, theta) -> G`` = M(q)⁻¹ Σ_w, the noise map of q̈ (eq. 3.1).

    Σ_w [N·m·s^½] (n × n) maps n standard Brownian motions to the white torque noise; the
    thesis's σ_w is Σ_w = σ_w I. A robot's default scenario takes Σ_w = σ_a M(q_c), an
    acceleration noise σ_a on every joint at the reference's centre whatever the coupling.
    """
    n = ws.n
    q = ca.SX.sym("q", n)
    sigma_w = ca.SX.sym("sigma_w", n, n)
    theta = ca.SX.sym("theta", ws.n_theta)
    M = _flat(ws, "M")(q, theta)
    G = spd_solve(M, sigma_w)
    return kernels.function(ws, "G", [q, sigma_w, theta], [G], ["q", "sigma_w", "theta"], ["G"])


#: The SDE's Functions by name, each ``builder(ws) -> ca.Function`` θ last, beside the robot's
#: own (:meth:`Workspace.function <symbolic.codegen.workspace.Workspace.function>` builds
#: either once per workspace).
BUILDERS = {"psi": psi_function, "psi_jac": psi_jac_function, "G": G_function,
            "psi_implicit": psi_implicit_function}
