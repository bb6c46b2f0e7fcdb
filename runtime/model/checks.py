"""The model's checks (``itogen check``): each returns one :class:`Check`.

Checks compare the symbolic derivation with independent references (the thesis's printed
equations, a textbook closed form, sympy, finite differences) and the generated code with
the in-memory Functions. They import ``symbolic`` because they cross-check it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from itogen.runtime.core.checks import Check, claim, rel_error

#: Random states per check.
N_STATES = 64
SEED = 20261214


def _states(model, count=N_STATES, seed=SEED):
    """Joint positions inside the model's range and velocities in ±2 rad/s, (count, n) each."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(model.q_lower, model.q_upper, size=(count, model.n))
    qdot = rng.uniform(-2.0, 2.0, size=(count, model.n))
    return q, qdot


def _batch(fn, *columns):
    """Evaluate a single-output Function over stacked inputs (rows = samples) with ``map``.

    Returns (count, rows, cols), or (count, rows) for a column-vector output.
    """
    count = columns[0].shape[0]
    rows, cols = fn.sparsity_out(0).shape
    out = np.array(fn.map(count)(*[np.atleast_2d(c).T for c in columns]))
    out = out.reshape(rows, count, cols).transpose(1, 0, 2)
    return out[:, :, 0] if cols == 1 else out


# -- thesis references --------------------------------------------------------------------

def thesis_N(q, qdot, a):
    """The thesis's printed N1, N3 (eqs. 4.6–4.7), written out independently; (count, 2)."""
    q3, qd1, qd3 = q[:, 1], qdot[:, 0], qdot[:, 1]
    s, c, s2, c2 = np.sin(q3), np.cos(q3), np.sin(2 * q3), np.cos(2 * q3)
    N1 = (-2 * a[1] * qd1 * qd3 * s2 + 2 * a[2] * qd1 * qd3 * c2 + a[3] * qd1 * qd3 * c
          - a[4] * qd1 * qd3 * s)                                                  # Eq. (4.6)
    N3 = (2 * a[1] * qd1**2 * c * s - a[2] * qd1**2 * c2 - 0.5 * a[3] * qd1**2 * c
          + 0.5 * a[4] * qd1**2 * s + a[6] * s + a[7] * c)                         # Eq. (4.7)
    return np.column_stack([N1, N3])


def _workspace(model):
    from itogen.symbolic.codegen.workspace import Workspace

    return Workspace(model)


def _model_N(model, q, qdot):
    theta = np.tile(model.param_nominal, (q.shape[0], 1))
    return _batch(_workspace(model).function("N"), q, qdot, theta)


def check_phantom_thesis_N() -> Check:
    from itogen.symbolic.dynamics.models import phantom_omni

    model = phantom_omni("consistent")
    q, qdot = _states(model)
    err = rel_error(_model_N(model, q, qdot), thesis_N(q, qdot, model.param_nominal))
    return claim("phantom_N_equals_thesis_4.6_4.7", "max relative error", err, "≤", 1e-12,
                 f"derived N (consistent m11) vs printed N1, N3 at {N_STATES} random states")


def check_phantom_printed_m11() -> Check:
    """The printed m11 (4.4) does not give the printed N (4.6–4.7); the gap has a closed form."""
    from itogen.symbolic.dynamics.models import phantom_omni

    model = phantom_omni("printed")
    q, qdot = _states(model)
    a = model.param_nominal
    ref = thesis_N(q, qdot, a)
    gap = _model_N(model, q, qdot) - ref
    shift = math.sqrt(2) * (a[4] - a[3]) * np.sin(q[:, 1] + math.pi / 4)
    predicted = np.column_stack([shift * qdot[:, 0] * qdot[:, 1], -0.5 * shift * qdot[:, 0]**2])
    discrepancy = float(np.abs(gap).max() / np.abs(ref).max())
    residual = rel_error(gap, predicted)
    return claim(
        "phantom_printed_m11_inconsistent", "relative gap of N", discrepancy, ">", 1e-6,
        "printed m11 (4.4) gives N differing from (4.6–4.7) by up to "
        f"{discrepancy:.3g} (relative); the gap is ΔN1 = √2(α5−α4) q̇1q̇3 sin(q3+π/4), "
        f"ΔN3 = −(√2/2)(α5−α4) q̇1² sin(q3+π/4) to {residual:.1e}; passes when detected",
        also={"the gap is the closed form's to 1e-10": residual <= 1e-10})


def planar2_closed_form(q, qdot, theta):
    """Textbook 2-link M and N (COM at l/2, I = m l²/12, gravity −y); (count, 2, 2), (count, 2)."""
    l1, l2, m1, m2, g = theta[:5]
    c1, c2 = l1 / 2, l2 / 2
    I1, I2 = m1 * l1**2 / 12, m2 * l2**2 / 12
    cq2 = np.cos(q[:, 1])
    M11 = I1 + I2 + m1 * c1**2 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * cq2)
    M12 = I2 + m2 * (c2**2 + l1 * c2 * cq2)
    M22 = (I2 + m2 * c2**2) * np.ones_like(cq2)
    M = np.stack([np.stack([M11, M12], -1), np.stack([M12, M22], -1)], -2)
    h = m2 * l1 * c2 * np.sin(q[:, 1])
    g1 = (m1 * c1 + m2 * l1) * g * np.cos(q[:, 0]) + m2 * c2 * g * np.cos(q[:, 0] + q[:, 1])
    g2 = m2 * c2 * g * np.cos(q[:, 0] + q[:, 1])
    N1 = -h * (2 * qdot[:, 0] * qdot[:, 1] + qdot[:, 1] ** 2) + g1
    N2 = h * qdot[:, 0] ** 2 + g2
    return M, np.column_stack([N1, N2])


def check_planar2_closed_form() -> Check:
    from itogen.symbolic.dynamics.models import planar_arm

    model = planar_arm(2)
    q, qdot = _states(model)
    theta = np.tile(model.param_nominal, (N_STATES, 1))
    M_ref, N_ref = planar2_closed_form(q, qdot, model.param_nominal)
    M = _batch(_workspace(model).function("M"), q, theta)
    err = max(rel_error(M, M_ref), rel_error(_model_N(model, q, qdot), N_ref))
    return claim("planar2_equals_closed_form", "max relative error", err, "≤", 1e-12,
                 "planar 2-link M, N vs the textbook closed form")


def _model(source: str):
    """A built-in model by name, or a URDF's model for a path ending in .urdf."""
    from itogen.symbolic.dynamics.models import from_urdf, load_model

    return from_urdf(source) if str(source).endswith(".urdf") else load_model(source)


def check_casadi_vs_sympy(name: str, *, build: Callable | None = None) -> Callable[[], Check]:
    """CasADi's M, N against the sympy twin's; ``build()`` gives the model (default: the
    model ``name`` names)."""
    def run() -> Check:
        model = build() if build else _model(name)
        M_sym, N_sym = model.sympy_functions()
        q, qdot = _states(model, count=16)
        theta = model.param_nominal
        M_ref = np.array([M_sym(qi, theta) for qi in q], float)
        N_ref = np.array([np.ravel(N_sym(qi, vi, theta)) for qi, vi in zip(q, qdot)], float)
        M = np.array([model.M(qi) for qi in q])
        N = np.array([model.N(qi, vi) for qi, vi in zip(q, qdot)])
        err = max(rel_error(M, M_ref), rel_error(N, N_ref))
        return claim(f"casadi_equals_sympy[{name}]", "max relative error", err, "≤", 1e-12,
                     "CasADi vs independent sympy derivation of M, N")

    run.__name__ = f"casadi_equals_sympy[{name}]"
    return run


def check_psi_jac_fd(name: str, *, build: Callable | None = None) -> Callable[[], Check]:
    """psi_jac against central differences of psi; ``build()`` as for
    :func:`check_casadi_vs_sympy`."""
    def run() -> Check:
        model = build() if build else _model(name)
        ws = _workspace(model)
        psi, jac = ws.function("psi"), ws.function("psi_jac")
        q, qdot = _states(model, count=8)
        rng = np.random.default_rng(SEED + 1)
        h, n2, worst = 1e-6, 2 * model.n, 0.0
        for qi, vi in zip(q, qdot):
            x = np.concatenate([qi, vi])
            tau = rng.uniform(-0.1, 0.1, model.n)
            J = np.array(jac(x, tau, model.param_nominal))
            E = np.eye(n2) * h
            J_fd = np.column_stack([
                (np.array(psi(x + E[k], tau, model.param_nominal))
                 - np.array(psi(x - E[k], tau, model.param_nominal))).ravel() / (2 * h)
                for k in range(n2)])
            worst = max(worst, rel_error(J_fd, J))
        return claim(f"psi_jac_equals_central_differences[{name}]", "max relative error", worst,
                     "≤", 1e-6, f"exact psi_jac vs central differences (h = {h:g})")

    run.__name__ = f"psi_jac_equals_central_differences[{name}]"
    return run


def check_generated_equivalence(name: str) -> Callable[[], Check]:
    """Compiled C, the .casadi files and the in-memory Functions agree to 1e-12."""

    def run() -> Check:
        from itogen.runtime.core.loader import load, load_serialized
        from itogen.runtime.core.scenario import load_scenario
        from itogen.symbolic.codegen.committed import load_workspace
        from itogen.symbolic.codegen.groups import all_functions

        ws = load_workspace(name)
        model = ws.model
        # Chapter 5's functions have their own checks: the references leave them out.
        references = all_functions(dataclasses.replace(
            ws, options=dataclasses.replace(ws.options, sensitivity=False)))
        generated = load(name, require_compiled=False)
        rng = np.random.default_rng(SEED + 2)
        scenario = load_scenario("test-a")
        worst_c = worst_file = 0.0
        info = generated.manifest["functions"]
        # Chapter 5 functions (10⁴-sample horizons) are checked by the sensitivity checks.
        compiled = [f for f in generated.function_names if info[f].get("compiled", True)
                    and not info[f]["group"].startswith("sensitivity")]
        for fname in compiled:
            vm = references[fname]
            saved = load_serialized(generated.folder, fname, generated.manifest)
            for _ in range(1 if vm.name().startswith("closed_loop") else 8):
                args = _plausible_inputs(vm, model, rng, generated, scenario)
                ref = _outputs(vm, args)
                worst_c = max(worst_c, *map(rel_error, _outputs(getattr(generated, fname),
                                                                args), ref))
                worst_file = max(worst_file, *map(rel_error, _outputs(saved, args), ref))
        worst = max(worst_c, worst_file)
        kind = "compiled C" if generated.compiled else "NO compiler: VM fallback"
        return claim(f"generated_equals_vm[{name}]", "max relative error", worst, "≤", 1e-12,
                     f"{kind} vs in-memory Function: {worst_c:.1e}; .casadi files: "
                     f"{worst_file:.1e}; {len(compiled)} functions",
                     also={"compiled": generated.compiled})

    run.__name__ = f"generated_equals_vm[{name}]"
    return run


def _outputs(fn, args) -> list[np.ndarray]:
    """All outputs of a CasADi Function call as dense arrays."""
    return [np.array(o) for o in fn.call(list(args))]


def _plausible_inputs(fn, model, rng, gen, scenario):
    """Inputs by name: q-like in range, θ near nominal, covariances SPD, the loop state and
    parameters of ``scenario`` (Test A) with a random perturbation; anything else uniform in
    ±1."""
    from itogen.runtime.control.simulate import initial_state

    n = model.n
    x_d0 = np.concatenate([rng.uniform(-0.3, 0.3, n), rng.uniform(-1, 1, n)])
    B = rng.standard_normal((2 * n, 2 * n))
    ctrl = scenario.ctrl_vector(gen.manifest["layouts"]["ctrl"], n)
    known = {
        "theta": model.param_nominal * (1 + 0.05 * rng.uniform(-1, 1, model.param_nominal.size)),
        "q": rng.uniform(model.q_lower, model.q_upper), "x": x_d0, "x_hat": x_d0,
        "x_post": x_d0, "x_d": x_d0 + 0.01 * rng.standard_normal(2 * n),
        "P": 1e-4 * (B @ B.T + np.eye(2 * n)), "ctrl": ctrl,
        "s0": initial_state(gen, scenario, scenario.reference(np.zeros(1))[0][:, 0]),
        "dt": 1e-3, "r_var": 1e-7, "sigma_w": 1e-3 * np.eye(n), "sigma_a": 1e-2,
        "coulomb": rng.uniform(0, 0.5, n), "v_eps": 1e-2,     # a dry friction, as a URDF's
    }
    known["P_post"], known["s"] = known["P"], known["s0"]
    known["theta_plant"] = known["theta"]
    C = rng.standard_normal((3 * n, 3 * n))
    force_state = {                          # the force observer's [q; q̇; τ_ext] and its P
        "x_hat": np.r_[x_d0, 0.1 * rng.standard_normal(n)],
        "P": 1e-4 * (C @ C.T + np.eye(3 * n))}
    args = []
    for i in range(fn.n_in()):
        name, shape = fn.name_in(i), fn.sparsity_in(i).shape
        value = known.get(name)
        if value is not None and np.size(value) != shape[0] * shape[1]:
            value = force_state.get(name)
        if value is not None and np.size(value) == shape[0] * shape[1]:
            args.append(np.reshape(value, shape, order="F"))
        elif name in ("x_d", "qddot_d"):           # a horizon of references
            x_ref, qddot_ref = scenario.reference(np.arange(shape[1]) * 1e-3)
            args.append(x_ref if name == "x_d" else qddot_ref)
        else:
            args.append(rng.uniform(-1, 1, shape))
    return args


def foundation_checks(*, quick: bool = False, memo=None) -> list[Callable[[], Check]]:
    """The checks of the foundation, in report order (``quick``: the generated-code
    equivalence on the Phantom only, which spares compiling the planar arm; they share nothing
    with the report: ``memo`` is left)."""
    return [
        check_phantom_thesis_N,
        check_phantom_printed_m11,
        check_planar2_closed_form,
        *(check_casadi_vs_sympy(m) for m in ("phantom_omni", "phantom_omni_printed",
                                             "planar_arm_2", "planar_arm_3")),
        *(check_psi_jac_fd(m) for m in ("phantom_omni", "planar_arm_2")),
        *(check_generated_equivalence(m)
          for m in (("phantom_omni",) if quick else ("phantom_omni", "planar_arm_2"))),
    ]
