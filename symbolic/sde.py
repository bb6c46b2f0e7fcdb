"""Stochastic robot model: drift psi, its exact Jacobian psi_jac and noise map G (thesis §3.2).

.. math:: dq = \\dot q\\,dt, \\quad d\\dot q = M^{-1}(\\tau - N)\\,dt
          + M^{-1}\\Sigma_w\\,dB

psi, psi_jac and G are kernels (:mod:`symbolic.kernels`): each is one flat SX expression in
itself, and every composite that needs the dynamics calls them.
"""

from __future__ import annotations

import casadi as ca

from itogen.symbolic import kernels


def spd_solve(A, B):
    """A⁻¹B for a symmetric positive definite A by an LDLᵀ factorisation written out in SX.

    n³/6 multiplications for the factor and n² per right-hand side; no pivoting (A ≻ 0), no
    square roots. Cheaper and shorter than CasADi's general symbolic QR behind ``ca.solve``.
    """
    L, D = ldl_factor(A)
    n = len(D)

    def back(y):                               # D Lᵀ x = y
        x = [None] * n
        for i in reversed(range(n)):
            x[i] = y[i] / D[i] - sum((L[k][i] * x[k] for k in range(i + 1, n)), ca.SX(0))
        return x

    return _solve_columns(L, back, B)


def ldl_factor(A):
    """A = L D Lᵀ of a symmetric positive definite A in SX: L (unit lower, rows of lists) and
    D (a list); log det A = Σ log D_i."""
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    D = [None] * n
    for j in range(n):
        D[j] = A[j, j] - sum((L[j][k] ** 2 * D[k] for k in range(j)), ca.SX(0))
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum((L[i][k] * L[j][k] * D[k] for k in range(j)),
                                     ca.SX(0))) / D[j]
    return L, D


def gaussian_nll(nu, S):
    """−log N(ν; 0, S) = ½ log det S + ½ νᵀS⁻¹ν + (n/2) log 2π, by S = L D Lᵀ."""
    L, D = ldl_factor(S)
    n = len(D)
    y = _solve_columns(L, lambda y: y, nu)     # L y = ν: νᵀS⁻¹ν = Σ y_i²/D_i
    return sum((0.5 * ca.log(D[i]) + 0.5 * y[i] ** 2 / D[i] for i in range(n)),
               ca.SX(0)) + 0.5 * n * ca.log(2 * ca.pi)


def _solve_columns(L, back, B):
    """Column by column: L y = b (L unit lower, rows of lists), then ``back(y)``."""
    n = len(L)
    columns = []
    for c in range(B.shape[1]):
        y = []
        for i in range(n):                     # L y = b
            y.append(B[i, c] - sum((L[i][k] * y[k] for k in range(i)), ca.SX(0)))
        columns.append(ca.vertcat(*back(y)))
    return ca.horzcat(*columns)


def lu_factor(A):
    """A = L U (L unit lower, U upper) written out in SX, no pivoting: for matrices near an
    SPD one (M + hD + h²K), whose leading minors are positive. Returns the rows of both."""
    n = A.shape[0]
    U = [[A[i, j] for j in range(n)] for i in range(n)]
    L = [[None] * n for _ in range(n)]
    for k in range(n):
        for i in range(k + 1, n):
            L[i][k] = U[i][k] / U[k][k]
            for j in range(k + 1, n):
                U[i][j] = U[i][j] - L[i][k] * U[k][j]
    return L, U


def lu_solve(factors, B):
    """A⁻¹B from :func:`lu_factor`'s ``(L, U)``, column by column."""
    L, U = factors
    n = len(U)

    def back(y):                               # U x = y
        x = [None] * n
        for i in reversed(range(n)):
            x[i] = (y[i] - sum((U[i][k] * x[k] for k in range(i + 1, n)), ca.SX(0))) / U[i][i]
        return x

    return _solve_columns(L, back, B)


def _flat(ws, name):
    return ws.flat_view().function(name)


def forward_dynamics(ws, q, qdot, tau, theta):
    """F = M⁻¹(τ − N) [rad/s²] as a flat SX expression (eq. 3.1), by LDLᵀ, not an inverse."""
    M = _flat(ws, "M")(q, theta)
    N = _flat(ws, "N")(q, qdot, theta)
    return spd_solve(M, tau - N)


def psi_expression(ws):
    """Symbols ``(x, tau, theta)`` and ``psi = [qdot; F]`` (eq. 3.3)."""
    n = ws.n
    x = ca.SX.sym("x", 2 * n)
    tau = ca.SX.sym("tau", n)
    theta = ca.SX.sym("theta", ws.n_theta)
    q, qdot = x[:n], x[n:]
    psi = ca.vertcat(qdot, forward_dynamics(ws, q, qdot, tau, theta))
    return x, tau, theta, psi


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

    (Panda: 17.3 k instead of 26.5 k SX instructions, equal to 1.4e-15.)
    """
    x, tau, theta, psi = psi_expression(ws)
    model = ws.model
    if model.inverse_dynamics is None:
        jac = ca.jacobian(psi, x)
    else:
        n = model.n
        a = ca.SX.sym("qddot", n)
        ID = model.inverse_dynamics(x[:n], x[n:], a, theta)
        J = ca.Function("id_jac", [x, a, theta], [ca.jacobian(ID, x)])(x, psi[n:], theta)
        M = _flat(ws, "M")(x[:n], theta)
        jac = ca.vertcat(ca.horzcat(ca.SX.zeros(n, n), ca.SX.eye(n)), -spd_solve(M, J))
    return kernels.function(ws, "psi_jac", [x, tau, theta], [jac], ["x", "tau", "theta"],
                            ["psi_jac"], dense=False)


def generated(ws, *, sx_only: bool = False) -> dict[str, list]:
    """The ``dynamics`` group: the model's own Functions (M, N, energy, C, psi, psi_jac, G)."""
    return {"dynamics": [ws.function(name) for name in ws.model.function_builders()]}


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
