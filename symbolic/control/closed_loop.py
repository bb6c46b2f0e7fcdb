"""One closed-loop sample (plant, measurement, control step) and its ``mapaccum`` (thesis §4.7).

The loop state is ``s = [x; x_hat; vec P; aux; tau_prev; vec K_prev]``. Per sample the inputs
are the reference (x_d, qddot_d at t_k) and standard-normal noise: ``v`` (n) for the encoders,
``w`` (n × n_sub) for the Euler–Maruyama substeps of the plant (eq. 3.1). Noise is an
input because CasADi has no random generator; numpy draws it from a seed.
"""

from __future__ import annotations

import casadi as ca

from itogen.symbolic.control import control_step
from itogen.symbolic.dynamics import linalg
from itogen.symbolic.entries import mapaccum_entry
from itogen.symbolic.kernels import JOINT_MATRIX, JOINTS, SCALAR, STATE, THETA, Port, kernel
from itogen.symbolic.stochastic import sde

#: Euler–Maruyama substeps per control sample.
N_SUB = 10
#: Samples per generated ``closed_loop_sim`` call; longer horizons chain calls.
CHUNK = 1000


def state_layout(n: int) -> list[tuple[str, int]]:
    """Names and sizes of the loop state's entries."""
    n2 = 2 * n
    return [("x", n2), ("x_hat", n2), ("P", n2 * n2), ("aux", n2), ("tau_prev", n),
            ("K_prev", n * n2)]


def output_layout(n: int) -> list[tuple[str, int]]:
    """Names and sizes of the per-sample output column of ``closed_loop_sim``."""
    n2 = 2 * n
    return [("x", n2), ("x_post", n2), ("tau", n), ("Kp", n * n), ("Kd", n * n),
            ("status", 1)]


def _split(vec, layout):
    out, k = {}, 0
    for name, size in layout:
        out[name] = vec[k:k + size]
        k += size
    return out


def plant_step(ws, x, tau, w, dt, sigma_w, sigma_a, theta, n_sub=N_SUB):
    """Euler–Maruyama over one sample, τ held: x ← x + h psi + G̃ √h ξ (eqs. 3.1, 3.3), the
    friction taken at the end of each substep (:func:`plant_substep`)."""
    substep = plant_substep(ws)
    h = dt / n_sub
    for j in range(n_sub):
        x = substep(x, tau, w[:, j], h, sigma_w, sigma_a, theta)
    return x


@kernel("x_next")
def plant_substep(ws, x: STATE, tau: JOINTS, w: JOINTS, h: SCALAR, sigma_w: JOINT_MATRIX,
                  sigma_a: SCALAR, theta: THETA):
    r"""One Euler–Maruyama substep of length h [s] with standard-normal w (eq. 3.1):

    .. math:: x + h\,\psi(x, \tau) + \tilde G(q)\sqrt h\,w
              = x + h\,\psi(x, \tau + \Sigma_w w / \sqrt h)

    since G̃ = [0; M⁻¹Σ_w] is psi's own M⁻¹ on the torque (the acceleration noise σ_a w as
    the torque σ_a M(q) w): one forward-dynamics call, no
    separate M⁻¹ (half the plant's cost for a 7-joint arm). The friction is taken at the end
    of the substep (``psi_implicit``: drift-implicit in the damping), so a URDF's stiff joint
    damping cannot make the plant explode; without friction this is the explicit step.
    """
    noise = (sigma_w @ w + sigma_a * (ws.function("M")(x[:ws.n], theta) @ w)) / ca.sqrt(h)
    return x + h * ws.function("psi_implicit")(x, tau + noise, h, theta)


@kernel("x_next", "a_x", "a_tau", "a_w")
def plant_substep_lin(ws, x: STATE, tau: JOINTS, h: SCALAR, sigma_w: JOINT_MATRIX,
                      sigma_a: SCALAR, theta: THETA):
    r"""The noise-free substep of :func:`plant_substep` and its Jacobians at w = 0, by the
    substep's acceleration a (x⁺ = x + h[q̇; a]): ``a_x`` = ∂a/∂x, ``a_tau`` = ∂a/∂τ and
    ``a_w`` = ∂a/∂w = ∂a/∂τ (Σ_w + σ_a M(q))/√h (the substep's noise enters as a torque), so
    that ∂x⁺/∂x = I + h[[0, I], a_x], ∂x⁺/∂τ = h[0; a_tau], ∂x⁺/∂w = h[0; a_w].

    a solves (M + hD) a = τ − N, so

    .. math:: \partial a/\partial x = (M + hD)^{-1}\big(M\,\partial_x\psi(x, Ma + N)
              - h\,\partial_x(Da)\big),\quad \partial a/\partial\tau = (M + hD)^{-1}

    (:func:`~symbolic.stochastic.sde.inverse_dynamics_jacobian`): psi_jac, M, N and friction_jac
    calls and two n × n solves, not a Jacobian of psi_implicit's own expression.
    """
    n = ws.n
    x_next = x + h * ws.function("psi_implicit")(x, tau, h, theta)
    a = (x_next[n:] - x[n:]) / h
    ID_x, M = sde.inverse_dynamics_jacobian(ws, x, a, theta)
    D = ws.function("friction_jac")(x[:n], x[n:], theta)
    M_h = M if D.nnz() == 0 else M + h * D
    rhs = ca.horzcat(-ID_x - h * sde.friction_rate(ws, x, a, theta), ca.SX.eye(n))
    da = linalg.spd_solve(M_h, rhs)                         # [∂a/∂x, ∂a/∂τ]
    a_tau = da[:, 2 * n:]
    return x_next, da[:, :2 * n], a_tau, a_tau @ (sigma_w + sigma_a * M) / ca.sqrt(h)


LOOP_STATE = Port(lambda ws, **options: (sum(size for _, size in state_layout(ws.n)), 1))
PLANT_NOISE = Port(lambda ws, *, n_sub, **options: (ws.n * n_sub, 1))
CTRL = Port(lambda ws, **options: (control_step.ctrl_size(ws), 1))


def _step_name(ws, *, law, observer, n_sub):
    return f"closed_loop_step_{ws.registry.loop_suffix(*ws.registry.resolve(law, observer))}"


@kernel("s_next", "y", name=_step_name)
def closed_loop_step(ws, s: LOOP_STATE, x_d: STATE, qddot_d: JOINTS, v: JOINTS, w: PLANT_NOISE,
                     ctrl: CTRL, theta_plant: THETA, theta: THETA, *, law, observer,
                     n_sub=N_SUB):
    """``closed_loop_step_<law>(s, x_d, qddot_d, v, w, ctrl, theta_plant, theta) -> (s_next, y)``.

    ``theta_plant`` drives the simulated robot, ``theta`` the observer and controller (the
    model the controller believes): equal for nominal runs, different for robustness (§6).
    ``law``, ``observer``: by name (:meth:`symbolic.control.loop_specs.Registry.resolve`).
    """
    n, n2 = ws.n, 2 * ws.n
    w = ca.reshape(w, n, n_sub)
    step = control_step.control_step_function(ws, law, observer)
    p = control_step.unpack_ctrl(ws, ctrl)
    st = _split(s, state_layout(n))
    z = st["x"][:n] + ca.sqrt(p["r_var"]) * v                    # z_k = q(t_k) + v_k
    out = step(z=z, x_hat=st["x_hat"], P=ca.reshape(st["P"], n2, n2), aux=st["aux"], x_d=x_d,
               qddot_d=qddot_d, tau_prev=st["tau_prev"],
               K_prev=ca.reshape(st["K_prev"], n, n2), ctrl=ctrl, theta=theta)
    x_next = plant_step(ws, st["x"], out["tau"], w, p["dt"], p["sigma_w"], p["sigma_a"],
                        theta_plant, n_sub)
    K = ca.horzcat(out["Kp"], out["Kd"])
    s_next = ca.vertcat(x_next, out["x_next"], ca.vec(out["P_next"]), out["aux_next"],
                        out["tau"], ca.vec(K))
    y = ca.vertcat(st["x"], out["x_post"], out["tau"], ca.vec(out["Kp"]), ca.vec(out["Kd"]),
                   out["status"])
    return s_next, y


def closed_loop_step_function(ws, law, observer=None, *, n_sub=N_SUB) -> ca.Function:
    """The closed-loop step of ``law`` with ``observer`` (names; see :func:`closed_loop_step`)."""
    law_spec, obs = ws.registry.resolve(law, observer)
    return closed_loop_step(ws, law=law_spec.name, observer=obs.name, n_sub=n_sub)


def closed_loop_sim_function(ws, law, observer=None, *, n_sub=N_SUB, chunk=CHUNK
                             ) -> ca.Function:
    """``closed_loop_sim_<law>``: ``chunk`` samples by one ``mapaccum`` of the closed-loop step.

    Inputs: s0, x_d (2n × chunk), qddot_d (n × chunk), v (n × chunk), w (n·n_sub × chunk),
    ctrl, theta_plant, theta. Outputs: the state after each sample (its last column continues
    the run) and the per-sample outputs y (:func:`output_layout`).
    """
    step = closed_loop_step_function(ws, law, observer, n_sub=n_sub)
    sim = step.mapaccum("sim", chunk)
    per_sample = ("x_d", "qddot_d", "v", "w")           # one column per sample
    args = {"s0": ca.MX.sym("s0", step.sparsity_in("s"))}
    for name in step.name_in()[1:]:
        args[name] = (ca.MX.sym(name, step.size1_in(name), chunk) if name in per_sample
                      else ca.MX.sym(name, step.sparsity_in(name)))
    s_all, y = sim(*args.values())     # ctrl, θ broadcast over the chunk
    name = step.name().replace("closed_loop_step_", "closed_loop_sim_")
    return ca.Function(name, list(args.values()), [s_all, y], list(args), ["s", "y"])


def generated(ws, *, sx_only: bool = False) -> dict[str, list]:
    """One group per generated loop, ``control_<law>[_<observer>]``: its control step and its
    closed-loop simulation (a mapaccum of the closed-loop step; left out when ``sx_only``)."""
    groups = {}
    for law, obs in ws.generated_loops():
        entries = [control_step.control_step_function(ws, law.name, obs.name)]
        if not sx_only:
            step = closed_loop_step_function(ws, law.name, obs.name)
            sim = closed_loop_sim_function(ws, law.name, obs.name)
            entries.append(mapaccum_entry(step, sim, CHUNK))
        groups[f"control_{ws.registry.loop_suffix(law, obs)}"] = entries
    return groups


def layouts(ws) -> dict:
    """What runtime needs to pack inputs and read outputs without importing symbolic."""
    n = ws.n
    return {
        "ctrl": control_step.control_layout(ws),
        "loop_state": state_layout(n),
        "loop_output": output_layout(n),
        "n_sub": N_SUB,
        "chunk": CHUNK,
        "status_bits": {"measurement_skipped": control_step.STATUS_MEASUREMENT_SKIPPED,
                        "gain_guard": control_step.STATUS_GAIN_GUARD,
                        "saturated": control_step.STATUS_SATURATED,
                        "nonfinite": control_step.STATUS_NONFINITE},
        "loops": [[law.name, _manifest_observer(ws, law, obs),
                   ws.registry.loop_suffix(law, obs)] for law, obs in ws.generated_loops()],
    }


def _manifest_observer(ws, law, obs) -> str:
    """The observer a loop's manifest record names. Manifest format 2 records a loop whose
    law fixes its own observer (the workbook's low-pass) as "cd-ekf"; runtime finds loops by
    the registry, not by this label, which stays as it is until the format changes."""
    return ws.registry.default_observer if law.observer is not None else obs.name
