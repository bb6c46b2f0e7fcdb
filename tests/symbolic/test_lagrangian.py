"""Euler–Lagrange derivation against independent references (eq. 4.1).

References: the thesis's printed N1, N3 (eqs. 4.6–4.7), the textbook closed form of the 2-link
arm, link Jacobians of an n-link arm written out from its geometry, and sympy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from itogen.symbolic.dynamics.lagrangian import ModelError, RobotModel
from itogen.symbolic.dynamics.models import load_model, load_model_file, phantom_omni, planar_arm
from tests.helpers import assert_close, rates, vectors

RTOL = 1e-12
N_STATES = 200


# -- Phantom Omni: the thesis's printed N1, N3 -------------------------------------------------


def thesis_N_terms(q, qdot, a):
    """The terms of N1 and N3 exactly as eqs. (4.6)–(4.7) print them, q = [q1, q3]."""
    a1, a2, a3, a4, a5, a6, a7, a8 = a
    q3 = q[1]
    d1, d3 = qdot
    N1 = [
        -2 * a2 * d1 * d3 * np.sin(2 * q3),
        2 * a3 * d1 * d3 * np.cos(2 * q3),
        a4 * d1 * d3 * np.cos(q3),
        -a5 * d1 * d3 * np.sin(q3),
    ]
    N3 = [
        2 * a2 * d1**2 * np.cos(q3) * np.sin(q3),
        -a3 * d1**2 * np.cos(2 * q3),
        -0.5 * a4 * d1**2 * np.cos(q3),
        0.5 * a5 * d1**2 * np.sin(q3),
        a7 * np.sin(q3),
        a8 * np.cos(q3),
    ]
    return np.array(N1), np.array(N3)


def thesis_N(q, qdot, a):
    """N = [N1, N3] of eqs. (4.6)–(4.7) and the size of its terms (for the tolerance)."""
    N1, N3 = thesis_N_terms(q, qdot, a)
    scale = max(np.abs(N1).sum(), np.abs(N3).sum())
    return np.array([N1.sum(), N3.sum()]), scale


def phantom_states(model, seed):
    """Random (q, qdot, θ): q in range, |qdot| ≤ 20 rad/s, θ in the Table 4.2 box."""
    rng = np.random.default_rng(seed)
    for _ in range(N_STATES):
        q = rng.uniform(model.q_lower, model.q_upper)
        qdot = rng.uniform(-20, 20, size=2)
        theta = model.param_nominal + model.param_halfwidth * rng.uniform(-1, 1, size=8)
        yield q, qdot, theta


def test_phantom_N_equals_thesis_eqs_4_6_and_4_7(models):
    model = models["phantom_omni"]
    for q, qdot, theta in phantom_states(model, seed=46):
        expected, scale = thesis_N(q, qdot, theta)
        assert_close(model.N(q, qdot, theta), expected, RTOL, scale, f"N at q={q}, qdot={qdot}")


def test_phantom_M_is_corrected_m11_and_alpha6(models):
    model = models["phantom_omni"]
    for q, _, a in phantom_states(model, seed=44):
        q3 = q[1]
        m11_terms = np.array([a[0], a[1] * np.cos(2 * q3), a[2] * np.sin(2 * q3),
                              a[3] * np.sin(q3), a[4] * np.cos(q3)])
        expected = np.diag([m11_terms.sum(), a[5]])
        assert_close(model.M(q, a), expected, RTOL, np.abs(m11_terms).sum(), f"M at q={q}")


def test_phantom_printed_variant_does_not_reproduce_thesis_N(models):
    """Eq. (4.4) as printed is inconsistent with (4.6)–(4.7) by exactly these terms."""
    model = models["phantom_omni_printed"]
    worst_gap = 0.0
    for q, qdot, a in phantom_states(model, seed=47):
        expected, scale = thesis_N(q, qdot, a)
        N = model.N(q, qdot, a)
        scale = max(scale, np.abs(N).max())
        s = math.sqrt(2) * (a[4] - a[3]) * np.sin(q[1] + np.pi / 4)
        assert_close(N[0] - expected[0], s * qdot[0] * qdot[1], RTOL, scale,
                     f"N1(printed) − N1(thesis) at q={q}, qdot={qdot}")
        assert_close(N[1] - expected[1], -0.5 * s * qdot[0] ** 2, RTOL, scale,
                     f"N3(printed) − N3(thesis) at q={q}, qdot={qdot}")
        worst_gap = max(worst_gap, np.abs(N - expected).max() / scale)
    assert worst_gap > 1e-3, "the printed variant should visibly differ from eqs. (4.6)–(4.7)"


def test_phantom_unknown_variant_raises():
    with pytest.raises(ModelError, match="variant"):
        phantom_omni("typo")


# -- planar 2-link arm: textbook closed form ---------------------------------------------------


def two_link_closed_form(q, qdot, lengths, masses, g):
    """Textbook M, N of a 2-link arm (COM at l_i/2, I_i = m_i l_i²/12, q1 from the x axis)."""
    l1, l2 = lengths
    m1, m2 = masses
    c1, c2 = l1 / 2, l2 / 2
    I1, I2 = m1 * l1**2 / 12, m2 * l2**2 / 12
    c = np.cos(q[1])
    M11 = I1 + I2 + m1 * c1**2 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * c)
    M12 = I2 + m2 * (c2**2 + l1 * c2 * c)
    M22 = I2 + m2 * c2**2
    M = np.array([[M11, M12], [M12, M22]])
    h = m2 * l1 * c2 * np.sin(q[1])
    g1 = (m1 * c1 + m2 * l1) * g * np.cos(q[0]) + m2 * c2 * g * np.cos(q[0] + q[1])
    g2 = m2 * c2 * g * np.cos(q[0] + q[1])
    N = np.array([-h * (2 * qdot[0] * qdot[1] + qdot[1] ** 2) + g1, h * qdot[0] ** 2 + g2])
    N_scale = (m2 * l1 * c2 * (qdot[0] ** 2 + 2 * abs(qdot[0] * qdot[1]) + qdot[1] ** 2)
               + (m1 * c1 + m2 * l1 + 2 * m2 * c2) * g)
    return M, N, N_scale


positive = st.floats(0.1, 3.0)


@settings(max_examples=25)
@given(lengths=st.tuples(positive, positive), masses=st.tuples(positive, positive),
       g=st.floats(1.0, 20.0), q=vectors([-np.pi] * 2, [np.pi] * 2), qdot=rates(2, 10.0))
def test_planar_arm_2_equals_textbook_closed_form(lengths, masses, g, q, qdot):
    model = planar_arm(2, lengths, masses, g=g)
    M, N, N_scale = two_link_closed_form(q, qdot, lengths, masses, g)
    assert_close(model.M(q), M, RTOL, np.abs(M).max(), "M")
    assert_close(model.N(q, qdot), N, RTOL, N_scale, "N")


def test_planar_arm_parameter_vector_layout(models):
    model = models["planar_arm_2_friction"]
    assert model.param_names == ("l1", "l2", "m1", "m2", "g", "d1", "d2")
    np.testing.assert_array_equal(model.param_nominal, [0.5, 0.4, 2.0, 1.5, 9.81, 0.1, 0.2])


# -- planar n-link arm: link Jacobians from the geometry ---------------------------------------


def planar_reference(q, qdot, lengths, masses, g):
    """M and N of a planar arm from its link Jacobians, written without any Lagrangian.

    M = Σ m_i J_viᵀ J_vi + I_i J_wiᵀ J_wi;  N = Σ m_i J_viᵀ (J̇_vi qdot) + Σ m_i g ∂y_ci/∂q, where
    J̇_vi qdot is the centripetal acceleration −Σ_k r_k φ̇_k² (cos φ_k, sin φ_k) of the centre of
    mass (r_k = l_k for the links before i, l_i/2 for link i) and J_wi qdot = φ̇_i is linear.
    """
    n = len(q)
    phi, phidot = np.cumsum(q), np.cumsum(qdot)
    M = np.zeros((n, n))
    N = np.zeros(n)
    scale = 0.0
    for i in range(n):
        r = np.array([*lengths[:i], lengths[i] / 2])  # lever arms of links 0..i
        Jv = np.zeros((2, n))
        for j in range(i + 1):  # joint j turns links j..i
            Jv[0, j] = -np.sum(r[j:] * np.sin(phi[j:i + 1]))
            Jv[1, j] = np.sum(r[j:] * np.cos(phi[j:i + 1]))
        Jw = np.array([[1.0] * (i + 1) + [0.0] * (n - i - 1)])
        inertia = masses[i] * lengths[i] ** 2 / 12
        M += masses[i] * Jv.T @ Jv + inertia * Jw.T @ Jw
        a_centripetal = -np.array([np.sum(r * phidot[:i + 1] ** 2 * np.cos(phi[:i + 1])),
                                   np.sum(r * phidot[:i + 1] ** 2 * np.sin(phi[:i + 1]))])
        N += masses[i] * Jv.T @ a_centripetal + masses[i] * g * Jv[1]
        scale += masses[i] * r.sum() * (np.sum(r * phidot[:i + 1] ** 2) + g)
    return M, N, scale


@pytest.mark.parametrize("n", [1, 3, 4])
@settings(max_examples=10)
@given(data=st.data())
def test_planar_arm_equals_link_jacobian_reference(n, data):
    lengths = data.draw(st.tuples(*[positive] * n), label="lengths")
    masses = data.draw(st.tuples(*[positive] * n), label="masses")
    q = data.draw(vectors([-np.pi] * n, [np.pi] * n), label="q")
    qdot = data.draw(rates(n, 10.0), label="qdot")
    model = planar_arm(n, lengths, masses)
    M, N, N_scale = planar_reference(q, qdot, lengths, masses, 9.81)
    assert_close(model.M(q), M, RTOL, np.abs(M).max(), "M")
    assert_close(model.N(q, qdot), N, RTOL, N_scale, "N")


def test_planar_arm_3_default_equals_link_jacobian_reference(models):
    model = models["planar_arm_3"]
    rng = np.random.default_rng(3)
    for _ in range(N_STATES):
        q, qdot = rng.uniform(-np.pi, np.pi, 3), rng.uniform(-10, 10, 3)
        M, N, N_scale = planar_reference(q, qdot, (0.5, 0.4, 0.3), (2.0, 1.5, 1.0), 9.81)
        assert_close(model.M(q), M, RTOL, np.abs(M).max(), f"M at q={q}")
        assert_close(model.N(q, qdot), N, RTOL, N_scale, f"N at q={q}, qdot={qdot}")


@pytest.mark.parametrize("friction", [[0.1, 0.2], 0.3])
def test_planar_arm_friction_adds_exactly_D_qdot(models, friction):
    plain = models["planar_arm_2"]
    rough = planar_arm(2, friction=friction)
    d = np.broadcast_to(np.asarray(friction, float), (2,))
    rng = np.random.default_rng(12)
    for _ in range(N_STATES):
        q, qdot = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-10, 10, 2)
        N_plain = plain.N(q, qdot)
        scale = np.abs(N_plain).max() + np.abs(d * qdot).max()
        assert_close(rough.N(q, qdot) - N_plain, d * qdot, RTOL, scale, f"D qdot at q={q}")
        np.testing.assert_array_equal(rough.M(q), plain.M(q))


# -- CasADi against the independent sympy derivation -------------------------------------------


@pytest.mark.parametrize("key", ["phantom_omni", "phantom_omni_printed", "planar_arm_2",
                                 "planar_arm_3", "planar_arm_2_friction"])
def test_casadi_derivation_equals_sympy_derivation(models, key):
    model = models[key]
    M_sympy, N_sympy = model.sympy_functions()
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = rng.uniform(model.q_lower, model.q_upper)
        qdot = rng.uniform(-10, 10, model.n)
        theta = model.param_nominal * rng.uniform(0.8, 1.2, model.param_nominal.size)
        M_ref = np.asarray(M_sympy(q, theta), dtype=float)
        N_ref = np.asarray(N_sympy(q, qdot, theta), dtype=float).reshape(-1)
        M = model.M(q, theta)
        N = model.N(q, qdot, theta)
        assert_close(M, M_ref, RTOL, np.abs(M_ref).max(), f"{key}: M at q={q}")
        N_static = model.N(q, 0 * qdot, theta)  # gravity; the rest is velocity terms
        N_scale = np.abs(N_static).max() + np.abs(N_ref - N_static).max()
        assert_close(N, N_ref, RTOL, N_scale, f"{key}: N at q={q}, qdot={qdot}")


# -- malformed models raise ModelError ---------------------------------------------------------


def _pendulum_kinetic(m, q, qdot, th):
    return 0.5 * th[0] * th[1] ** 2 * qdot[0] ** 2


def _pendulum_potential(m, q, th):
    return -th[0] * th[2] * th[1] * m.cos(q[0])


def test_mass_matrix_not_positive_definite_names_model_and_q():
    def kinetic(m, q, qdot, th):
        return 0.5 * (th[0] + m.cos(q[0])) * qdot[0] ** 2  # m11 < 0 where cos q < −0.5

    with pytest.raises(ModelError) as info:
        RobotModel(name="wobbly", n=1, param_names=["a"], param_nominal=[0.5],
                   kinetic=kinetic, potential=lambda m, q, th: 0 * q[0])
    message = str(info.value)
    assert "'wobbly'" in message and "positive definite" in message
    q_text = message.split("q = [", 1)[1].split("]", 1)[0]
    assert math.cos(float(q_text)) < -0.5, f"the reported q must be a bad one: {message}"


def test_phantom_on_full_circle_is_rejected_where_m11_is_negative(models):
    """With Table 4.2's values m11 < 0 for q3 ∈ [−3.03, −2.12] rad."""
    base = models["phantom_omni"]
    with pytest.raises(ModelError) as info:
        RobotModel(name="phantom_full_circle", n=2, param_names=base.param_names,
                   param_nominal=base.param_nominal, kinetic=base.kinetic,
                   potential=base.potential, q_lower=[-np.pi] * 2, q_upper=[np.pi] * 2)
    message = str(info.value)
    assert "'phantom_full_circle'" in message
    q = np.array([float(v) for v in message.split("q = [", 1)[1].split("]", 1)[0].split()])
    assert -3.04 <= q[1] <= -2.11, message


def test_kinetic_energy_not_quadratic_in_qdot_raises():
    with pytest.raises(ModelError, match=r"'quartic'.*not of the form"):
        RobotModel(name="quartic", n=1, param_names=["a"], param_nominal=[1.0],
                   kinetic=lambda m, q, qdot, th: th[0] * qdot[0] ** 4,
                   potential=lambda m, q, th: 0 * q[0])


@pytest.mark.parametrize("kwargs", [
    dict(param_names=["mass", "length", "g"], param_nominal=[1.0, 2.0]),
    dict(param_names=["mass", "length"], param_nominal=[1.0, 2.0, 9.81]),
    dict(param_names=["mass", "length", "g"], param_nominal=[1.0, 2.0, 9.81],
         param_halfwidth=[0.1, 0.1]),
    dict(param_names=["mass", "length", "g"], param_nominal=[1.0, 2.0, 9.81],
         param_halfwidth=[0.1, -0.1, 0.0]),
    dict(param_names=["mass", "length"], param_nominal=[1.0, 2.0]),  # potential reads th[2]
])
def test_wrong_parameter_counts_raise(kwargs):
    with pytest.raises(ModelError, match="'pendulum'"):
        RobotModel(name="pendulum", n=1, kinetic=_pendulum_kinetic,
                   potential=_pendulum_potential, **kwargs)


@pytest.mark.parametrize("args", [
    dict(n=2, lengths=[0.5, 0.4, 0.3], masses=[1.0, 1.0]),
    dict(n=2, lengths=[0.5, 0.4], masses=[1.0]),
    dict(n=2, lengths=[0.5, -0.4], masses=[1.0, 1.0]),
    dict(n=5),  # no defaults for n = 5
    dict(n=0),
])
def test_planar_arm_bad_arguments_raise(args):
    with pytest.raises(ModelError, match="planar_arm"):
        planar_arm(**args)


PENDULUM_FILE = '''
"""A user's model file: a point-mass pendulum, θ = [mass, length, g]."""
from itogen.symbolic.dynamics.lagrangian import RobotModel


def build():
    return RobotModel(
        name="user_pendulum", n=1, param_names=["mass", "length", "g"],
        param_nominal=[0.7, 1.3, 9.81],
        kinetic=lambda m, q, qdot, th: 0.5 * th[0] * th[1] ** 2 * qdot[0] ** 2,
        potential=lambda m, q, th: -th[0] * th[2] * th[1] * m.cos(q[0]),
    )
'''


def test_user_model_file_loads(tmp_path):
    path = tmp_path / "pendulum.py"
    path.write_text(PENDULUM_FILE)
    model = load_model_file(path)
    assert isinstance(model, RobotModel) and model.name == "user_pendulum"
    mass, length, g = 0.7, 1.3, 9.81
    for q, qdot in [(0.3, -2.0), (-2.9, 5.0), (1.0, 0.0)]:
        assert_close(model.M([q]), [[mass * length**2]], RTOL, mass * length**2, "M")
        assert_close(model.N([q], [qdot]), [mass * g * length * np.sin(q)], RTOL,
                     mass * g * length, "N")


@pytest.mark.parametrize(("source", "match"), [
    ("X = 1\n", "defines no build"),
    ("build = 3\n", "defines no build"),
    ("def build():\n    return 42\n", "not a RobotModel"),
    ("def build():\n    raise RuntimeError('boom')\n", "boom"),
    ("import nonexistent_module_xyz\n", "failed to import"),
])
def test_bad_user_model_file_raises(tmp_path, source, match):
    path = tmp_path / "bad_model.py"
    path.write_text(source)
    with pytest.raises(ModelError, match=match) as info:
        load_model_file(path)
    assert "bad_model.py" in str(info.value)


def test_missing_model_file_and_unknown_name_raise(tmp_path):
    with pytest.raises(ModelError, match="does not exist"):
        load_model_file(tmp_path / "absent.py")
    with pytest.raises(ModelError, match="phantom_omni"):  # the message lists the known names
        load_model("no_such_model")
