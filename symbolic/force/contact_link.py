"""The force EKF whose unknown is the force at one point of one link: x = [q; q̇; f; τ_m], f the
world-frame force [N] at the point c (link frame [m]), acting on the arm as τ_ext = J_c(q)ᵀ f
(J_c the point's linear-velocity Jacobian), and τ_m [N·m] the model's error torque at each
joint (the dry friction that sticks where the model's tanh lets go, an inertia's error), each
a random walk. The external torque is J_cᵀ f alone: a tool touching the world pushes with a
force, not with n free torques, and what the model gets wrong at a joint stays there.

Built per (model, link), outside the generated model's groups (its C is compiled into the
model's cache folder on first use: :func:`runtime.core.urdf.contact_link_library`).
"""

from __future__ import annotations

import casadi as ca

from itogen.symbolic.dynamics.linalg import gaussian_nll
from itogen.symbolic.dynamics.models.link_kinematics import link_kinematics_function
from itogen.symbolic.force.force_ekf import NLL_CHUNK, observer_step

#: The contact's unknown: a force (a wrench would be 6); the model's error torques follow it.
FORCE = 3
#: The step's ports, in order: the joint force EKF's, then the contact point.
PORTS = ("z", "tau", "x_hat", "P", "dt", "r_var", "sigma_w", "sigma_a", "sigma_f", "rate",
         "coulomb", "v_eps", "theta", "point")


def contact_load_function(model, link: str) -> ca.Function:
    """``contact_load(q, u, point) -> (tau, B, D)`` with u = [f; τ_m]: the torque on the arm
    τ = B u, B = [J_cᵀ  I] (n × (3 + n)) at the point c = ``point`` of ``link``
    (p_c = p + R c, J_c = ∂p_c/∂q), and D = ∂τ/∂q (n × n), which the EKF's linearisation
    needs (the lever arms turn with q)."""
    n = model.n
    q, u, c = ca.SX.sym("q", n), ca.SX.sym("u", FORCE + n), ca.SX.sym("point", 3)
    R, p, _ = link_kinematics_function(model, link)(q)
    B = ca.horzcat(ca.jacobian(p + R @ c, q).T, ca.SX.eye(n))
    tau = B @ u
    return ca.Function("contact_load", [q, u, c], [tau, B, ca.jacobian(tau, q)],
                       ["q", "u", "point"], ["tau", "B", "D"])


def _symbols(ws):
    n = ws.n
    k = FORCE + n
    m = 2 * n + k
    shapes = {"z": (n, 1), "tau": (n, 1), "x_hat": (m, 1), "P": (m, m), "dt": (1, 1),
              "r_var": (1, 1), "sigma_w": (n, n), "sigma_a": (1, 1), "sigma_f": (k, 1),
              "rate": (k, 1), "coulomb": (n, 1), "v_eps": (1, 1),
              "theta": (ws.n_theta, 1), "point": (3, 1)}
    return {name: ca.SX.sym(name, *shapes[name]) for name in PORTS}


def contact_link_functions(ws, link: str, *, chunk: int = NLL_CHUNK) -> list[ca.Function]:
    """``force_link_step`` (the ports of :data:`PORTS`; the outputs of the joint force EKF's
    step, x and P of size 2n + 3 + n; σ_f and the rates per entry of u = [f; τ_m]),
    ``force_link_nll`` (``chunk`` samples of it by one ``mapaccum``, as ``force_filter_nll``:
    ``x_all``, ``P_all``, ``nll``) and ``force_link_jacobian(q, point) -> J``, the point's J_c
    (3 × n), which turns the estimates of f into external torques."""
    load_fn = contact_load_function(ws.model, link)
    sym = _symbols(ws)

    def load(q, f):
        return load_fn(q, f, sym["point"])

    args = [sym[name] for name in PORTS]
    outs = observer_step(ws, *args[:-1], load=load)
    step = ca.Function("force_link_step", args, list(outs), list(PORTS),
                       ["x_post", "P_post", "x_next", "P_next", "Phi", "nu", "S", "skipped"])
    weight = ca.SX.sym("weight")
    inner = [sym["x_hat"], sym["P"], sym["z"], sym["tau"], weight] + [
        sym[name] for name in PORTS if name not in ("x_hat", "P", "z", "tau")]
    inner_names = ["x_hat", "P", "z", "tau", "weight"] + [
        name for name in PORTS if name not in ("x_hat", "P", "z", "tau")]
    nll = ca.if_else(weight > 0, weight * gaussian_nll(outs[5], outs[6]), 0)
    nll_step = ca.Function("force_link_nll_step", inner, [outs[2], outs[3], nll], inner_names,
                           ["x_next", "P_next", "nll"])
    accum = nll_step.mapaccum("accum", chunk, 2)
    per_sample = ("z", "tau", "weight")
    margs = {name: (ca.MX.sym(name, nll_step.size1_in(name), chunk) if name in per_sample
                    else ca.MX.sym(name, nll_step.sparsity_in(name))) for name in inner_names}
    x, P, total = accum(*margs.values())
    chunked = ca.Function("force_link_nll", list(margs.values()), [x, P, total], list(margs),
                          ["x_all", "P_all", "nll"])
    q, c = ca.SX.sym("q", ws.n), sym["point"]
    B = load_fn(q, ca.SX.zeros(FORCE + ws.n), c)[1]
    jacobian = ca.Function("force_link_jacobian", [q, c], [B[:, :FORCE].T], ["q", "point"],
                           ["J"])
    return [step, chunked, jacobian]
