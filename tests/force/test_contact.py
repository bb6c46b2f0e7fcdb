"""The contact scenario: the surface's force law, the plant that applies it (τ_ext = J_vᵀ f),
``itogen simulate --scenario contact`` writing a record that ``itogen force`` reads, and its
refusals; the force fit's chunked likelihood and the momentum observer's fast recursion against
the sample-by-sample generated steps they replace."""

from __future__ import annotations

import json

import casadi as ca
import numpy as np
import pytest

from itogen.runtime.force.record import read_force_record
from itogen.symbolic.codegen.workspace import Workspace
from itogen.symbolic.dynamics.models import from_urdf
from itogen.symbolic.dynamics.models.link_kinematics import link_kinematics_function
from itogen.symbolic.force.contact_plant import contact_force, contact_plant_function
from tests.core.test_records import assert_refused
from tests.force.test_force_cli import pendulum_generated  # noqa: F401 (autouse: generated first)
from tests.helpers import robot_urdf, run_itogen
from tests.symbolic.force_records import (
    DT,
    assert_beats_the_tuned_observer,
    stepped_record,
)

PENDULUM = robot_urdf("double_pendulum")


def _surface(normal=(0, 0, 1), offset=0.0, k=5000.0, b=50.0, mu=0.3, v_eps=0.01):
    return np.r_[normal, offset, k, b, mu, v_eps]


def _force(p, v, surface):
    P, V, S = ca.SX.sym("p", 3), ca.SX.sym("v", 3), ca.SX.sym("s", 8)
    f, depth = contact_force(P, V, S)
    out = ca.Function("f", [P, V, S], [f, depth])(p, v, surface)
    return np.array(out[0]).ravel(), float(out[1])


def test_the_surface_pushes_along_its_normal_and_never_pulls():
    f, depth = _force([0, 0, -0.01], [0, 0, 0], _surface())        # 1 cm in, at rest
    assert depth == pytest.approx(0.01) and f == pytest.approx([0, 0, 50.0])
    f, _ = _force([0, 0, -0.01], [0, 0, -0.2], _surface())          # moving in: + b v
    assert f[2] == pytest.approx(50.0 + 50 * 0.2)
    f, _ = _force([0, 0, -0.01], [0, 0, 5.0], _surface())           # leaving fast: no pull
    assert np.all(f == 0)
    f, depth = _force([0, 0, 0.01], [0, 0, -1.0], _surface())       # above it: nothing
    assert depth < 0 and np.all(f == 0)


def test_friction_opposes_the_sliding_and_is_bounded_by_mu_f_n():
    f, _ = _force([0, 0, -0.01], [0.5, -0.5, 0], _surface())
    f_t = f[:2]
    assert f_t @ np.array([0.5, -0.5]) < 0                          # against the sliding
    assert np.linalg.norm(f_t) <= 0.3 * f[2] * (1 + 1e-12)
    assert np.linalg.norm(f_t) == pytest.approx(0.3 * f[2], rel=1e-3)   # v ≫ v_ε: Coulomb


@pytest.fixture(scope="module")
def pendulum():
    model = from_urdf(PENDULUM)
    return (model, contact_plant_function(Workspace(model), "link2"),
            link_kinematics_function(model, "link2"))


def test_the_plant_applies_jv_transpose_f_and_is_the_closed_loop_plant_away_from_it(pendulum):
    from itogen.symbolic.control.closed_loop import plant_step

    model, plant, kinematics = pendulum
    n, theta = model.n, model.param_nominal
    x = np.array([0.3, -0.2, 0.5, -0.1])
    w = np.random.default_rng(0).standard_normal((n, 10))
    _, p, J = (np.array(a) for a in kinematics(x[:n]))
    p = p.ravel()
    args = dict(x=x, tau=[0.1, -0.05], w=w, dt=1e-3, sigma_w=1e-3 * np.eye(n), sigma_a=0.0,
                theta=theta)
    touching = _surface(normal=(0, 1, 0), offset=float(p[1]) + 0.01)      # 1 cm into it
    out = plant(**args, surface=touching)
    f, depth = _force(p, (J[:3] @ x[n:]).ravel(), touching)
    assert float(out["depth"]) == pytest.approx(0.01)
    np.testing.assert_allclose(np.array(out["force"]).ravel(), f, rtol=1e-12)
    np.testing.assert_allclose(np.array(out["tau_ext"]).ravel(), J[:3].T @ f, rtol=1e-12)
    away = plant(**args, surface=_surface(normal=(0, 1, 0), offset=-10.0))
    assert np.all(np.array(away["tau_ext"]) == 0)
    X, T, W = ca.SX.sym("x", 2 * n), ca.SX.sym("t", n), ca.SX.sym("w", n, 10)
    sw = ca.SX.sym("sw", n, n)
    ref = ca.Function("ref", [X, T, W, sw], [plant_step(Workspace(model), X, T, W, 1e-3, sw,
                                                        0.0, theta)])
    np.testing.assert_allclose(np.array(away["x_next"]).ravel(),
                               np.array(ref(x, args["tau"], w, args["sigma_w"])).ravel(),
                               rtol=1e-13, atol=1e-15)
    assert np.abs(np.array(out["x_next"]) - np.array(away["x_next"])).max() > 1e-6


def test_the_chunked_likelihood_is_the_filter_loops(pendulum):
    """``force_filter_nll`` (generated in C for every model) sums what :func:`run_filter`
    sums sample by sample, over a record that is not a whole number of chunks."""
    from itogen.runtime.core.fastcall import VMFunction
    from itogen.runtime.force.ekf import NoiseLevels, filter_nll, run_filter
    from itogen.symbolic.force.force_ekf import force_filter_nll_function, force_observer_step

    ws, t, q, qd, tau, ext = stepped_record(duration=0.33)
    z = q + 1e-4 * np.random.default_rng(1).standard_normal(q.shape)
    levels = NoiseLevels(sigma_q=1e-4, sigma_w=2e-3, sigma_f=(0.5, 0.2))
    theta = ws.model.param_nominal
    loop = run_filter(force_observer_step(ws), z, tau, dt=DT, theta=theta, levels=levels)
    chunked = VMFunction(force_filter_nll_function(ws, 64))
    total = filter_nll(chunked, z, tau, dt=DT, theta=theta, levels=levels)
    assert len(t) % 64 != 0
    assert total == pytest.approx(loop["nll"], rel=1e-12, abs=1e-9)


def test_the_momentum_observers_fast_recursion_is_the_generated_steps():
    """The grid's recursion in numpy (every K_O at once) against the generated step called
    sample by sample with its own integral, over a record with τ_ext stepping at 0.5 s."""
    from itogen.runtime.force.momentum import momentum_inputs, momentum_residual
    from itogen.symbolic.force.momentum_observer import momentum, momentum_observer_step

    ws, t, q, qd, tau, ext = stepped_record(duration=0.8)
    step, p_of, theta = momentum_observer_step(ws), momentum(ws), ws.model.param_nominal
    gains = np.array([25.0, 200.0])
    p0 = np.array(p_of(q=q[0], qdot=qd[0], theta=theta)["p"]).ravel()
    state = {"integral": np.zeros(2), "u_prev": np.zeros(2), "r_prev": np.zeros(2)}
    r = []
    for k in range(len(t)):
        out = step(q=q[k], qdot=qd[k], tau=tau[k], p0=p0, K_O=gains, dt=0.0 if k == 0 else DT,
                   coulomb=np.zeros(2), v_eps=1.0, theta=theta, **state)
        r.append(np.array(out["r"]).ravel())
        state = {"integral": np.array(out["integral_next"]).ravel(),
                 "u_prev": np.array(out["u"]).ravel(), "r_prev": r[-1]}
    fast = momentum_residual(*momentum_inputs(step, p_of, q, qd, tau, theta=theta),
                             np.array([gains, [1.0, 1.0]]), dt=DT)
    assert np.abs(np.array(r)).max() > 0.2                        # it sees the step
    np.testing.assert_allclose(fast[0], np.array(r), rtol=1e-10, atol=1e-12)
    from itogen.runtime.force.ekf import V_EPS

    coulomb = np.array([0.3, 0.1])                # a dry friction comes off u, nothing else
    moved, u = momentum_inputs(step, p_of, q, qd, tau, theta=theta)
    moved_f, u_f = momentum_inputs(step, p_of, q, qd, tau, theta=theta, coulomb=coulomb)
    np.testing.assert_array_equal(moved_f, moved)
    np.testing.assert_allclose(u - u_f, coulomb * np.tanh(qd / V_EPS), rtol=1e-12,
                               atol=1e-15)


@pytest.fixture(scope="module")
def contact_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("contact")
    proc = run_itogen("simulate", "--urdf", PENDULUM, "--scenario", "contact", "--link", "link2",
                  "--law", "fixed", "--out", out, "--json", cwd=out, timeout=900)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout), out


def test_simulate_contact_presses_twice_and_writes_a_force_record(contact_run):
    """On the pendulum the light link chatters on the surface (several short contacts per
    press, measured 8), all of them within the reference's two dips, one per 2 s period."""
    summary, out = contact_run
    assert summary["samples"] == 4000 and not summary["diverged"]
    spans = summary["contact_intervals_s"]
    assert spans[0][0] > 0.1 and {int(a // 2.0) for a, _ in spans} == {0, 1}, spans
    assert summary["normal_force_N"]["max"] > 0
    rec = read_force_record(out / "contact.csv", ["joint1", "joint2"])
    assert rec.tau_ext is not None and rec.q.shape == (4000, 2)
    touching = np.linalg.norm(rec.tau_ext, axis=1) > 0
    assert touching.mean() == pytest.approx(summary["contact_share"], abs=2e-3)
    assert (out / "contact.png").stat().st_size > 10_000
    assert json.loads((out / "summary.json").read_text())["link"] == "link2"


@pytest.mark.slow
def test_force_on_the_contact_record_of_ur5(tmp_path):
    """The yardstick on the simulator's own contact record: UR5's wrist pressing the
    default plane (two presses of ≈ 23 N), ``itogen force --tune`` with every noise level
    estimated. Measured (this machine): against the momentum observer on differences at its
    best (K_O 200, 50 Hz), the EKF 0.93 in contact (goal 0.9: not met) and 0.18 of its free
    false force, the smoother 0.16 and 0.12; the smoother's 2σ coverage 0.991; each press
    detected online within 6 ms; EKF false alarms 0 in free motion."""
    urdf = robot_urdf("ur5_robot")
    proc = run_itogen("simulate", "--urdf", urdf, "--scenario", "contact", "--link",
                  "wrist_3_link", "--law", "fixed", "--out", tmp_path, "--json", cwd=tmp_path,
                  timeout=1800)
    assert proc.returncode == 0, proc.stderr
    assert len(json.loads(proc.stdout)["contact_intervals_s"]) == 2
    proc = run_itogen("force", "--urdf", urdf, "--data", tmp_path / "contact.csv", "--tune",
                  "--link", "wrist_3_link", "--json", cwd=tmp_path, timeout=1800)
    assert proc.returncode == 0, proc.stderr
    errors = json.loads(proc.stdout)["errors"]
    assert_beats_the_tuned_observer(errors, ekf_contact=1.0)
    delays = errors["ekf"]["detection_delay_s"]
    assert len(delays) == 2 and all(d is not None and d <= 0.02 for d in delays), delays
    assert errors["ekf"]["false_alarm_rate_free"] <= 0.01, errors["ekf"]


def test_a_contact_table_in_a_scenario_file(tmp_path):
    path = tmp_path / "soft.toml"
    path.write_text("duration = 0.5\n[contact]\nstiffness = 2000.0\nfriction = 0.0\n")
    proc = run_itogen("simulate", "--urdf", PENDULUM, "--scenario", path, "--link", "link2",
                  "--law", "fixed", "--json", cwd=tmp_path, timeout=900)
    assert proc.returncode == 0, proc.stderr
    surface = json.loads(proc.stdout)["surface"]
    assert surface["stiffness"] == 2000.0 and surface["friction"] == 0.0
    assert surface["damping"] == 50.0                                 # contact.toml's


@pytest.mark.parametrize(("args", "toml", "needles"), [
    (["--scenario", "contact"], None, ["contact scenario needs --link"]),
    (["--scenario", "contact", "--link", "hand"], None, ["hand", "link2"]),
    (["--link", "link2"], None, ["--link names the link of the contact scenario"]),
    (["--link", "link2"], "[contact]\nstiffness = -1.0\n", ["contact.stiffness", "> 0"]),
    (["--link", "link2"], "[contact]\npress = 1.5\n", ["contact.press", "below 1"]),
    (["--link", "link2"], "[contact]\nwall = 1.0\n", ["unknown key 'contact.wall'"]),
], ids=["no_link", "unknown_link", "link_without_contact", "negative_stiffness", "press",
        "unknown_key"])
def test_contact_refusals_are_one_line(tmp_path, args, toml, needles):
    """(Each with --urdf; the contact scenario without it is refused in its own test.)"""
    if toml is not None:
        (tmp_path / "c.toml").write_text(toml)
        args = [*args, "--scenario", tmp_path / "c.toml"]
    proc = run_itogen("simulate", "--urdf", PENDULUM, *args, cwd=tmp_path, timeout=900)
    assert_refused(proc, *needles)


def _pendulum_with_friction(coulomb: float) -> str:
    """The double pendulum's URDF with a dry friction on both joints (and joint ranges that
    MuJoCo does not read as locked: the fixture's limits are 0..0)."""
    text = PENDULUM.read_text().replace(
        '<limit lower="0" upper="0" effort="0" velocity="0" />',
        '<limit lower="-3" upper="3" effort="10" velocity="10" />')
    return text.replace('<dynamics damping="0.05" />',
                        f'<dynamics damping="0.05" friction="{coulomb}" />')


@pytest.fixture(scope="module")
def mujoco_friction_record(tmp_path_factory):
    """MuJoCo's record of the pendulum with 0.05 N·m of dry friction per joint (its
    ``frictionloss``, read from the URDF), link2 pushed by 2 N from 0.8 to 1.5 s."""
    pytest.importorskip("mujoco")
    from itogen.runtime.force.record import ForceRecord, write_force_record
    from tests.force.mujoco_records import mujoco_record

    folder = tmp_path_factory.mktemp("mujoco")
    urdf = folder / "pendulum_friction.urdf"
    urdf.write_text(_pendulum_with_friction(0.05))
    t, z, tau, ext = mujoco_record(urdf.read_text(), ["joint1", "joint2"], body="link2",
                                   force=[0.0, 0.0, -2.0], q0=[0.3, -0.2])
    write_force_record(folder / "rec.csv", ForceRecord(t=t, q=z, tau=tau, dt=1e-3,
                                                       tau_ext=ext), ["joint1", "joint2"])
    return urdf, folder / "rec.csv"


def test_the_urdfs_friction_is_not_taken_for_a_force(mujoco_friction_record, tmp_path):
    """On MuJoCo's record, with the URDF's dry friction taken off the torque (its v_ε fitted
    with the noise: measured 0.13 rad/s), every estimate's false force in free motion falls
    (measured: 0.046 → 0.010 N·m, against the 0.05 N·m of friction) and the contact error
    with it (smoother 0.37 → 0.07, momentum observer on differences 0.39 → 0.14); what is
    left is at the velocity reversals, where MuJoCo's friction holds the joint and the
    smooth tanh lets go."""
    urdf, rec = mujoco_friction_record
    runs = {}
    for friction, flag in ((True, []), (False, ["--no-friction"])):
        proc = run_itogen("force", "--urdf", urdf, "--data", rec, "--tune", "--json", *flag,
                      cwd=tmp_path, timeout=900)
        assert proc.returncode == 0, proc.stderr
        runs[friction] = json.loads(proc.stdout)
        found = runs[friction]["friction"]
        assert found["declared"] == [0.05, 0.05] and found["modelled"] == friction
        assert (found["v_eps"] > 0) if friction else found["v_eps"] is None   # fitted, or none
        assert ("v_eps" in runs[friction]["levels"]["estimated"]) == friction
        assert runs[friction]["levels"]["sigma_q"] == pytest.approx(1e-5, rel=0.05)
    modelled, left_in = runs[True]["errors"], runs[False]["errors"]
    for name in ("ekf", "smoother", "mo_ekf", "mo_diff"):
        assert modelled[name]["rms_false_force_free"] <= 0.02, modelled[name]
        assert left_in[name]["rms_false_force_free"] >= 0.03, left_in[name]
    assert modelled["smoother"]["relative_rms_contact"] <= 0.1, modelled["smoother"]
    assert modelled["mo_diff"]["relative_rms_contact"] <= 0.2, modelled["mo_diff"]


@pytest.mark.slow
def test_xarm7_in_mujoco_with_its_friction(tmp_path):
    """xArm7 as MuJoCo simulates it (damping 10…2 N·m·s/rad and 1 N·m of dry friction per
    joint, read from the URDF), link7 pushed down by 20 N for 1 s, σ_q = 1e-5 rad; ``itogen
    force --tune`` with every level and v_ε fitted (≈ 3 min each). Measured, against the
    momentum observer on differences at its best (K_O 200, 20 Hz; 0.089 in contact, 0.40 N·m
    free): the EKF 0.95 in contact and 0.93 free, the smoother 0.60 and 0.502 (the goals:
    0.9, 0.7 and 0.5); 2σ coverage 0.92 / 0.90; false alarms 0.68 % / 0.58 %; detection
    5 ms / 0. Without the friction model the same record gives the smoother 0.15 in contact
    and 0.70 N·m free."""
    from itogen.runtime.force.record import ForceRecord, write_force_record
    from itogen.symbolic.dynamics.models import from_urdf
    from tests.force.mujoco_records import mujoco_record

    pytest.importorskip("mujoco")
    urdf = robot_urdf("xarm7")
    joints = list(from_urdf(urdf).joint_labels)
    t, z, tau, ext = mujoco_record(urdf.read_text(), joints, body="link7",
                                   force=[0.0, 0.0, -20.0], q0=[0, 0.3, 0, 1.2, 0, 0.9, 0],
                                   amplitude=0.2, duration=3.0, contact=(1.0, 2.0))
    rec = tmp_path / "xarm7.csv"
    write_force_record(rec, ForceRecord(t=t, q=z, tau=tau, dt=1e-3, tau_ext=ext), joints)
    proc = run_itogen("force", "--urdf", urdf, "--data", rec, "--tune", "--json", cwd=tmp_path,
                  timeout=1800)
    assert proc.returncode == 0, proc.stderr
    errors = json.loads(proc.stdout)["errors"]
    ratios = errors["against_mo_diff"]
    assert ratios["ekf"]["relative_rms_contact"] <= 1.0, ratios
    assert ratios["smoother"]["relative_rms_contact"] <= 0.7, ratios
    for name in ("ekf", "smoother"):
        assert errors[name]["coverage_2sigma"] >= 0.90, errors[name]
        assert errors[name]["false_alarm_rate_free"] <= 0.01, errors[name]
        assert all(d is not None and d <= 0.02 for d in errors[name]["detection_delay_s"])


def test_the_reports_force_table_puts_each_estimator_over_the_tuned_observer():
    import dataclasses

    from itogen.runtime.force.report import ForceOnArm, force_table
    from itogen.runtime.force.result import ForceResult

    def entry(contact, free, **more):
        return {"relative_rms_contact": contact, "rms_false_force_free": free, **more}

    errors = {"ekf": entry(0.2, 0.3, detection_delay_s=[0.004, None],
                           false_alarm_rate_free=0.001, coverage_2sigma=0.95),
              "smoother": entry(0.05, 0.1, detection_delay_s=[0.0],
                                false_alarm_rate_free=0.0, coverage_2sigma=0.97),
              "mo_ekf": entry(0.25, 0.5), "mo_diff": entry(0.4, 1.0)}
    force = ForceResult(**{**dict.fromkeys(f.name for f in dataclasses.fields(ForceResult)),
                           "errors": errors})
    table = force_table({"arm": ForceOnArm(contact={}, force=force)}).splitlines()
    assert table[2] == ("| arm | (a) EKF online | 0.2 | 0.3 | 0.50 / 0.30 | 4, missed | 0.10% "
                        "| 0.95 |")
    assert "| 0.62 / 0.50 | — | — | — |" in table[4] and "| 1.00 / 1.00 |" in table[5]
    assert len(table) == 6                                      # no online entry: no row
    errors["online"] = entry(0.1, 0.2, detection_delay_s=[0.0], false_alarm_rate_free=0.002,
                             coverage_2sigma=0.93)
    table = force_table({"arm": ForceOnArm(contact={}, force=force)}).splitlines()
    assert table[6] == ("| arm | (e) online at a 20 ms lag (fixed-lag smoother) | 0.1 | 0.2 "
                        "| 0.25 / 0.20 | 0 | 0.20% | 0.93 |")


def test_a_long_record_is_fitted_on_windows_spread_over_it():
    """Up to 4000 samples the noise fit reads the whole record; beyond, four windows of 1000
    from its start to its end, so that a contact late in a long record informs σ_f."""
    from itogen.runtime.force.run import fit_windows

    assert fit_windows(3000) == [slice(0, 3000)]
    windows = fit_windows(20_001)
    assert [w.stop - w.start for w in windows] == [1000] * 4
    assert windows[0].start == 0 and windows[-1].stop == 20_001
    assert all(a.stop <= b.start for a, b in zip(windows, windows[1:]))


def test_the_contact_scenario_without_a_urdf_is_refused(tmp_path):
    proc = run_itogen("simulate", "--scenario", "contact", "--link", "link2", cwd=tmp_path)
    assert_refused(proc, "--scenario contact needs --urdf PATH")
