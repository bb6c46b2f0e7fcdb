"""``itogen force --contact-link``: the unknown is the force at a point of one link. Its lever
arms (the symbolic J_cᵀ and ∂(J_cᵀ f)/∂q the EKF linearises with) against differences and the
link's kinematics; on a MuJoCo record of a push at a link's centre of mass, the estimate."""

from __future__ import annotations

import json

import numpy as np
import pytest

from itogen.runtime.force.record import ForceRecord, write_force_record
from tests.helpers import robot_urdf, run_itogen

PENDULUM = robot_urdf("double_pendulum")
JOINTS = ["joint1", "joint2"]
#: link2's centre of mass in its frame (the URDF's <inertial>): where MuJoCo pushes it
COM = "-0.0050107,0,0.10088"


def test_the_lever_arms_are_the_points_jacobian_and_its_derivative(tmp_path):
    """B = [J_cᵀ I] and D = ∂(B u)/∂q of the symbolic load (u = [f; τ_m]), against central
    differences of the point's position (from the link's kinematics R, p); and the compiled
    J_c the runtime turns f into external torques with, one sample and a batch."""
    import casadi as ca

    from itogen.runtime.core.urdf import contact_link_library, link_kinematics_for
    from itogen.runtime.force.contact_link import ContactLink
    from itogen.symbolic.dynamics.models import from_urdf
    from itogen.symbolic.force.contact_link import contact_load_function

    model = from_urdf(PENDULUM)
    load = contact_load_function(model, "link2")
    kin = ca.Function.load(str(link_kinematics_for(PENDULUM, "link2")))
    rng = np.random.default_rng(0)
    c, f, model_error = np.array([0.03, -0.02, 0.1]), rng.standard_normal(3), np.array([0.2, -0.1])
    u = np.r_[f, model_error]
    link = ContactLink("link2", tuple(c), str(contact_link_library(PENDULUM, "link2")))
    for q in rng.uniform(-2, 2, (4, 2)):
        tau, B, D = (np.asarray(v) for v in load(q, u, c))

        def point(q):
            R, p, _ = kin(q)
            return np.asarray(p).ravel() + np.asarray(R) @ c

        h = 1e-6
        J = np.stack([(point(q + h * e) - point(q - h * e)) / (2 * h) for e in np.eye(2)], 1)
        np.testing.assert_allclose(B, np.hstack([J.T, np.eye(2)]), atol=1e-8)
        np.testing.assert_allclose(tau.ravel(), J.T @ f + model_error, atol=1e-8)
        np.testing.assert_allclose(link.jacobians(q[None])[0], J, atol=1e-8)
        np.testing.assert_allclose(link.jacobians(np.stack([q, q]))[1], J, atol=1e-8)
        dtau = np.stack([(np.asarray(load(q + h * e, u, c)[0]).ravel()
                          - np.asarray(load(q - h * e, u, c)[0]).ravel()) / (2 * h)
                         for e in np.eye(2)], 1)
        np.testing.assert_allclose(D, dtau, atol=1e-7)


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    """MuJoCo's double pendulum, link2 pushed at its centre of mass from 0.8 to 1.5 s."""
    from pathlib import Path

    from tests.force.mujoco_records import mujoco_record

    t, z, tau, ext = mujoco_record(Path(PENDULUM).read_text(), JOINTS, body="link2",
                                   force=[1.5, 1.5, 1.5], duration=2.0, contact=(0.8, 1.5))
    return write_force_record(tmp_path_factory.mktemp("contact-link") / "rec.csv",
                              ForceRecord(t=t, q=z, tau=tau, dt=1e-3, tau_ext=ext), JOINTS)


@pytest.fixture(scope="module")
def estimated(record, tmp_path_factory):
    """``itogen force --contact-link link2`` at its centre of mass: (summary, --out folder)."""
    out = tmp_path_factory.mktemp("contact-link-out")
    proc = run_itogen("force", "--urdf", PENDULUM, "--data", record, "--tune",
                      "--contact-link", "link2", f"--contact-point={COM}", "--out", out,
                      "--json", cwd=out, timeout=900)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout), out


def test_the_force_at_the_contact_point_estimates_the_push(estimated):
    summary, out = estimated
    link = dict(summary["contact_link"])
    floors = link.pop("torque_floor")                  # the joint torques' own, per estimator
    assert link == {"link": "link2", "point": [-0.0050107, 0.0, 0.10088]}
    assert set(floors) == {"ekf", "smoother", "online"}
    assert all(len(f) == 2 and min(f) >= 0 for f in floors.values())
    levels = summary["levels"]
    assert len(levels["sigma_f"]) == 3 and "sigma_m" in levels["estimated"]   # f's, and one
    assert levels["sigma_f0"] == [1.0, 1.0, 1.0, 0.0, 0.0]   # the model error torques from 0
    ratios = summary["errors"]["against_mo_diff"]["online"]
    assert ratios["relative_rms_contact"] < 0.6 and ratios["rms_false_force_free"] < 0.6
    assert 0.9 <= summary["errors"]["online"]["coverage_2sigma"] <= 0.999
    table = np.genfromtxt(out / "force.csv", delimiter=",", names=True)
    force = np.stack([table[f"contact_force_{a}"] for a in "xyz"], 1)
    assert np.all(np.stack([table[f"contact_force_sigma_{a}"] for a in "xyz"], 1) > 0)
    # the planar arm feels the push in its plane: the force's projection there is the push's
    pushing = (table["t"] >= 0.9) & (table["t"] < 1.5)
    free = (table["t"] >= 0.2) & (table["t"] < 0.8)
    tau = np.stack([table[f"online_tau_{j}"] for j in (1, 2)], 1)
    assert np.linalg.norm(tau[pushing].mean(0)) > 5 * np.linalg.norm(tau[free].mean(0))
    assert np.abs(force[free]).mean() < 0.2 * np.abs(force[pushing]).mean()


def test_the_stream_of_a_contact_link_is_its_online_columns(record, estimated):
    """``itogen.force_observer`` at a --contact-link run's levels: that link's observer, whose
    estimates (τ_ext = J_cᵀ f, and f) are force.csv's online and contact_force columns."""
    import itogen
    from itogen.runtime.force.record import read_force_record

    _, out = estimated
    obs = itogen.force_observer(PENDULUM, levels=out / "force.json")
    assert obs.engine == "python" and obs.contact.link == "link2"
    rec = read_force_record(record, JOINTS)
    found = [obs.step(t, q, u) for t, q, u in zip(rec.t, rec.q, rec.tau)]
    found = [e for e in found if e is not None] + obs.finish()
    table = np.genfromtxt(out / "force.csv", delimiter=",", names=True)
    for name, values in (("online_tau_{}", [e.tau_ext for e in found]),
                         ("online_sigma_{}", [e.sigma for e in found])):
        expected = np.stack([table[name.format(j)] for j in (1, 2)], 1)
        np.testing.assert_allclose(values, expected, rtol=1e-8, atol=1e-9)
    for name, values in (("contact_force_{}", [e.force for e in found]),
                         ("contact_force_sigma_{}", [e.force_sigma for e in found])):
        expected = np.stack([table[name.format(a)] for a in "xyz"], 1)
        np.testing.assert_allclose(values, expected, rtol=1e-8, atol=1e-9)
    assert [e.contact for e in found] == list(table["contact"].astype(bool))
    with pytest.raises(ValueError, match="engine c"):
        itogen.force_observer(PENDULUM, levels=out / "force.json", engine="c")
    proc = run_itogen("c-example", "--force", "--urdf", PENDULUM, "--levels",
                      out / "force.json", "--data", record, "--out", out / "c", cwd=out)
    assert proc.returncode != 0 and "takes the joint torques' observer only" in proc.stderr


@pytest.mark.parametrize(("args", "needle"), [
    (["--contact-link", "link9"], "no such link in"),
    (["--contact-link", "link2", "--contact-point", "1,2"], "x,y,z in metres"),
    (["--contact-point", "0,0,0"], "--contact-point needs --contact-link"),
])
def test_contact_link_refusals_are_one_line(record, tmp_path, args, needle):
    proc = run_itogen("force", "--urdf", PENDULUM, "--data", record, *args, cwd=tmp_path)
    assert proc.returncode != 0
    assert needle in proc.stderr and proc.stderr.strip().count("\n") == 0, proc.stderr


def test_a_contact_link_needs_the_urdf(record, tmp_path):
    proc = run_itogen("force", "--model", "planar_arm_2", "--data", record, "--contact-link",
                      "link2", cwd=tmp_path)
    assert proc.returncode != 0 and "--contact-link needs --urdf" in proc.stderr, proc.stderr
