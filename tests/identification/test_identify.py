"""``itogen identify`` as a user runs it, on the double pendulum: a CAD guess (masses ±20 %,
centres ±1.5 cm, inertias ±30 %, no friction) identified back from records of the true arm (with
viscous friction) driven by the guess in closed loop; what DIR holds; the identified URDF read by
itogen and by Pinocchio and used by other commands; bad records refused in one line."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from itogen.runtime.force.record import ForceRecord, write_force_record
from itogen.runtime.identification.identify import identify
from itogen.runtime.identification.model import identification_model
from itogen.runtime.identification.payload import moved
from itogen.runtime.identification.report import mass_matrix_error
from itogen.runtime.identification.urdf_parameters import theta_of
from itogen.runtime.model.checks_urdf import pinocchio_model
from itogen.symbolic.dynamics.regressor import standard_parameters_function
from tests.core.test_records import assert_refused
from tests.helpers import robot_urdf, run_itogen

PENDULUM = robot_urdf("double_pendulum")


@pytest.mark.parametrize("robot", ["double_pendulum", "ur5_robot", "panda_arm"])
def test_theta_of_the_urdfs_own_parameters_is_its_theta(robot):
    model = identification_model(robot_urdf(robot))
    theta, f_c, f_o = theta_of(model, model.prior)
    np.testing.assert_allclose(theta, model.tree.layout.nominal, atol=1e-15)
    pi = np.array(standard_parameters_function(model.tree)(theta)).ravel()
    np.testing.assert_allclose(pi, model.prior[:model.inertial], atol=1e-15)
    assert not np.any(f_o)


def test_a_payload_moved_to_the_body_frame_is_the_parallel_axis_theorem():
    rng = np.random.default_rng(0)
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R *= np.sign(np.linalg.det(R))
    p, r, m = rng.normal(size=3), rng.normal(size=3), 1.7       # a point mass m at r
    pi = np.r_[m, m * r, 0, 0, 0, 0, 0, 0]
    I = m * (r @ r * np.eye(3) - np.outer(r, r))
    pi[4:] = I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]
    s = R @ r + p
    J = m * (s @ s * np.eye(3) - np.outer(s, s))
    expected = np.r_[m, m * s, J[0, 0], J[0, 1], J[1, 1], J[0, 2], J[1, 2], J[2, 2]]
    np.testing.assert_allclose(moved(pi, R, p), expected, atol=1e-12)


def test_open_loop_torques_without_noise_give_the_true_base_parameters(case):
    """A smooth trajectory and its exact torques τ = W(q, q̇, q̈) p: the low-pass leaves it (its
    frequencies are far below the cut-off) and the central differences are exact to
    O((ω Δ)²), so WLS gets the truth's base parameters back."""
    from itogen.runtime.identification.simulate import multisine

    truth, cad = case["truth"], case["cad"]
    t, q, qd, qdd = multisine(truth.limits, 6.0, seed=3)
    exact = ForceRecord(t=t, q=q, tau=truth.torque(q, qd, qdd), dt=1e-3)
    result = identify(cad, exact, method="wls")
    expected = cad.base.base_of(truth.prior)
    assert np.abs(result.base - expected).max() < 1e-4 * np.abs(expected).max()


@pytest.fixture(scope="module")
def identified(case):
    """``identify --method consistent`` and ``--method wls`` on the records, as a user runs it."""
    out = {}
    for method in ("consistent", "wls"):
        proc = run_itogen("identify", "--urdf", "cad.urdf", "--data", "rec.csv", "--validate",
                          "val.csv", "--method", method, "--out", f"out_{method}", "--json",
                          cwd=case["folder"])
        assert proc.returncode == 0, proc.stderr
        out[method] = (json.loads(proc.stdout), case["folder"] / f"out_{method}")
    return out


def test_the_outputs_are_written_and_the_summary_names_what_it_found(identified, case):
    summary, folder = identified["consistent"]
    assert sorted(p.name for p in folder.iterdir()) == ["identified.urdf", "identify.json",
                                                        "identify.png"]
    assert json.loads((folder / "identify.json").read_text()) == summary
    base = summary["base_parameters"]
    assert base["count"] == 12 == len(base["names"]) == len(base["values"]) == len(base["sigma"])
    for name, s in zip(base["names"], base["sigma"], strict=True):   # f_o is held: no σ
        assert (s is None) if "f_o" in name else (s is not None and s > 0), name
    assert set(summary["friction"]) == {"joint1", "joint2"}
    assert summary["real_bodies"] == {"link1": True, "link2": True}
    assert summary["condition_number"] > 1
    assert summary["time_s"] > 0
    for method in ("consistent", "wls"):
        errors = identified[method][0]["validation_error"]
        assert (errors["identified"]["relative_overall"]
                < errors["input_urdf"]["relative_overall"]), method


@pytest.fixture(scope="module")
def by_likelihood(case):
    """``--method ml`` in-process, its filter the packaged URDF's generated code (the same
    tree as cad.urdf, θ an input)."""
    from itogen.runtime.identification.likelihood import FilterModel

    gen, cad = case["gen"], case["cad"]
    fm = FilterModel.of(gen, cad)
    return identify(cad, case["rec_record"], case["val_record"], method="ml", filter_model=fm)


def test_maximum_likelihood_recovers_the_arm_with_an_honest_sigma(by_likelihood, case):
    """Closed loop with torque noise: ML through the filter improves on the guess's M(q), its
    base parameters lie within their CRLB σ of the truth about as often as a Gaussian would
    say (median |z| near 0.67), and σ_q is the record's."""
    truth, cad = case["truth"], case["cad"]
    result = by_likelihood
    assert (mass_matrix_error(cad, result.p, truth)
            < mass_matrix_error(cad, cad.prior, truth))
    expected = cad.base.base_of(truth.prior)
    z = [(b - e) / s for b, e, s in zip(result.base, expected, result.base_sigma, strict=True)
         if s is not None]
    assert len(z) >= 10
    assert np.median(np.abs(z)) < 1.5, z
    assert result.summary["noise_levels"]["sigma_q"] == pytest.approx(1e-4, rel=0.2)
    history = result.summary["negative_log_likelihood"]
    assert history[-1] < history[0]
    cost = result.summary["cost"]                          # what it cost, in filter runs
    assert cost["sensitivity_runs"] == result.summary["iterations"] + 1 + result.summary[
        "scoring_steps"]
    assert cost["likelihoods"] >= result.summary["iterations"]
    assert cost["likelihood_samples"] == len(case["rec_record"].t)


def test_least_squares_on_closed_loop_torques_is_biased_beside_the_likelihood(
        by_likelihood, identified, case):
    """IDIM-WLS and the consistent fit see the commanded τ, not the noise the plant felt: their
    M(q) is worse than maximum likelihood's on the same record, and their σ far too small
    (median |z| above 3)."""
    truth, cad = case["truth"], case["cad"]
    for method in ("wls", "consistent"):
        summary = identified[method][0]
        values = np.array(summary["base_parameters"]["values"])
        sigma = np.array(summary["base_parameters"]["sigma"], float)
        p = np.array([summary["standard_parameters"][name] for name in cad.names])
        assert (mass_matrix_error(cad, p, truth)
                > mass_matrix_error(cad, by_likelihood.p, truth)), method
        z = (values - cad.base.base_of(truth.prior)) / sigma
        assert np.median(np.abs(z[np.isfinite(z)])) > 3, method     # f_o held: no σ


def test_the_identified_urdf_changes_only_inertials_and_dynamics(identified, case):
    path = identified["consistent"][1] / "identified.urdf"
    before, after = (ET.parse(p).getroot() for p in (case["folder"] / "cad.urdf", path))
    for tag in ("joint", "link"):
        assert ([e.get("name") for e in before.iter(tag)]
                == [e.get("name") for e in after.iter(tag)])
    for a, b in zip(before.iter("joint"), after.iter("joint"), strict=True):
        for child in ("origin", "axis", "limit", "parent", "child"):
            ea, eb = a.find(child), b.find(child)
            assert (ea is None) == (eb is None) and (ea is None or ea.attrib == eb.attrib)
    summary = identified["consistent"][0]
    model = pinocchio_model(str(path))
    for name, link in summary["links"].items():
        inertia = model.inertias[model.getJointId(
            next(j.get("name") for j in after.iter("joint")
                 if j.find("child").get("link") == name))]
        assert abs(inertia.mass - link["mass"]) < 1e-12 * link["mass"]
        np.testing.assert_allclose(inertia.lever, link["com"], atol=1e-12)
    assert "f_o" in path.read_text()


def test_wls_reports_links_that_are_not_real_bodies_and_keeps_their_inertials(identified):
    summary, folder = identified["wls"]
    fake = [link for link, real in summary["real_bodies"].items() if not real]
    for link in fake:
        assert any(note.startswith(f"{link}:") for note in summary["notes"])


def test_the_identified_urdf_works_in_other_commands(identified, case):
    path = identified["consistent"][1] / "identified.urdf"
    proc = run_itogen("force", "--urdf", path, "--data", "val.csv", "--sigma-q", "1e-4",
                      cwd=case["folder"])
    assert proc.returncode == 0, proc.stderr
    proc = run_itogen("simulate", "--urdf", path, "--law", "fixed", "--seeds", "1",
                      cwd=case["folder"])
    assert proc.returncode == 0, proc.stderr


def _write(folder, name, record, joints=("joint1", "joint2")):
    return write_force_record(folder / name, record, list(joints))


@pytest.mark.parametrize("problem", ["nan", "joints", "short", "backwards", "contact",
                                     "still"])
def test_bad_records_are_refused_in_one_line_and_nothing_is_written(problem, case, tmp_path):
    rec = case["rec_record"]
    t, q, tau = rec.t.copy(), rec.q.copy(), rec.tau.copy()
    path, needle = tmp_path / "bad.csv", {"nan": "non-finite", "joints": "not among",
                                          "short": "too few", "backwards": "does not increase",
                                          "contact": "contact", "still": "still"}[problem]
    if problem == "nan":
        q[100, 1] = np.nan
    if problem in ("short",):
        t, q, tau = t[:40], q[:40], tau[:40]
    if problem == "backwards":
        t[50] = t[48]
    if problem == "still":
        q[:] = q[0]
    ext = None
    if problem == "contact":
        ext = np.zeros_like(q)
        ext[200:300, 0] = 1.0
    record = ForceRecord(t=t, q=q, tau=tau, dt=rec.dt, tau_ext=ext)
    if problem == "joints":
        text = _write(tmp_path, "ok.csv", record).read_text().replace("q_1", "q_elbow", 1)
        path.write_text(text)
    else:
        _write(tmp_path, "bad.csv", record)
    out = tmp_path / "out"
    proc = run_itogen("identify", "--urdf", case["folder"] / "cad.urdf", "--data", path,
                      "--method", "wls", "--out", out, cwd=tmp_path)
    assert_refused(proc, needle)
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]


def test_a_joint_held_still_is_named_and_keeps_the_urdfs_values(case):
    rec = case["rec_record"]
    q = rec.q.copy()
    q[:, 1] = q[0, 1]                      # joint 2 never moves
    still = ForceRecord(t=rec.t, q=q, tau=rec.tau, dt=rec.dt)
    cad = case["cad"]
    result = identify(cad, still, method="wls")
    hidden = result.summary["unexcited"]
    # link 2 still moves with joint 1, as one rigid body: only joint 2's velocity terms hide
    assert hidden == ["joint2.f_v", "joint2.f_c"]
    # and it is said to be at rest, where dry friction may hold it
    assert any(note.startswith("joint2:") and "sticks" in note
               for note in result.summary["notes"])
    prior = cad.base.base_of(cad.prior)
    for name in hidden:
        k = cad.base.names.index(name)
        assert result.base[k] == pytest.approx(prior[k], rel=1e-9, abs=1e-12)


def test_the_generated_regressor_is_the_models():
    """``full_regressor`` of a URDF's generated code (compiled C) equals the identification
    model's in-memory W."""
    import itogen
    from itogen.runtime.core.urdf import generated_for_urdf
    from itogen.runtime.identification.model import random_states

    model = identification_model(PENDULUM)
    gen = itogen.load(str(generated_for_urdf(PENDULUM, quiet=True)))
    fast = gen.fast("full_regressor")
    for q, v, a in zip(*random_states(model.limits, 5, seed=2), strict=True):
        np.testing.assert_allclose(np.asarray(fast(q, v, a)).reshape(model.n, -1),
                                   model.stacked(q[None], v[None], a[None]), atol=1e-12)


def test_friction_offsets_are_held_unless_asked_for(identified, case):
    """A URDF cannot hold f_o, so ``identify`` holds it at 0 by default (and says so);
    ``offsets=True`` fits it, with a σ."""
    summary, _ = identified["consistent"]
    assert all(f["f_o"] == 0 for f in summary["friction"].values())
    assert any("f_o held" in note for note in summary["notes"])
    fitted = identify(case["cad"], case["rec_record"], case["val_record"], method="wls",
                      offsets=True)
    offsets = [k for k, name in enumerate(case["cad"].base.names) if "f_o" in name]
    assert len(offsets) == 2
    assert all(fitted.base_sigma[k] is not None and fitted.base_sigma[k] > 0 for k in offsets)
    assert all(fitted.base[k] != 0 for k in offsets)
    assert not any("f_o held" in note for note in fitted.summary["notes"])


def test_a_payload_is_identified_alone(tmp_path):
    """The exact pendulum URDF, the arm carrying 0.1 kg more at (0.05, 0.01, 0) m of link2's
    frame (joint 2 turns about x: m, m c_y, m c_z and I_xx are the payload's base
    parameters): ``identify --payload link2`` finds its mass within 5 % and m c_y within 10 %
    (the closed loop biases least squares by a few per cent: measured 2.8 % on m), a real body
    with the consistent fit."""
    from itogen.runtime.core.loader import load
    from itogen.runtime.core.urdf import generated_for_urdf
    from itogen.runtime.identification.simulate import multisine, simulate_record
    from itogen.symbolic.identification.consistency import urdf_inertial_of
    from itogen.symbolic.identification.urdf_out import body_inertials, identified_urdf

    model = identification_model(PENDULUM)
    mass, r = 0.1, np.array([0.05, 0.01, 0.0])
    payload = np.r_[mass, mass * r, mass * (r @ r - r[0] ** 2), -mass * r[0] * r[1],
                    mass * (r @ r - r[1] ** 2), 0.0, 0.0, mass * (r @ r - r[2] ** 2)]
    b = [body[0].link.name for body in model.tree.bodies].index("link2")
    pi = model.prior[:model.inertial].copy()
    pi[10 * b:10 * b + 10] += payload
    inertials, _ = body_inertials(model.tree, pi)
    (tmp_path / "carrying.urdf").write_text(identified_urdf(
        PENDULUM, {"link2": urdf_inertial_of(pi[10 * b:10 * b + 10])}, {}, "with a payload"))
    carrying = identification_model(tmp_path / "carrying.urdf")
    gen = load(str(generated_for_urdf(PENDULUM, quiet=True)))
    theta = theta_of(carrying, carrying.prior)[0]
    reference = multisine(model.limits, 6.0, seed=4)
    M = gen.fast("M")
    record = simulate_record(gen.fast("psi"), theta, np.zeros(2), model.torque(*reference[1:]),
                             lambda q: M(q, gen.theta_nominal), reference, sigma_q=1e-5,
                             sigma_w=1e-3, seed=5)
    for method in ("wls", "consistent"):
        result = identify(model, record, method=method, payload="link2")
        found = result.payload
        names = found["names"]
        assert names[:3] == ["payload.m", "payload.mc_y", "payload.mc_z"], names
        for k, true, share in ((0, mass, 0.05), (1, mass * r[1], 0.10)):
            assert abs(found["values"][k] - true) < share * abs(true), (method, names[k])
            assert found["sigma"][k] > 0
        assert result.summary["payload_is_real_body"] or method == "wls"


def test_an_unknown_payload_link_is_refused_naming_the_links(case):
    proc = run_itogen("identify", "--urdf", "cad.urdf", "--data", "rec.csv", "--method", "wls",
                      "--payload", "gripper", "--out", "out_payload", cwd=case["folder"])
    assert_refused(proc, "gripper", "link1", "link2")


def test_identify_without_a_urdf_is_refused_in_one_line(tmp_path):
    proc = run_itogen("identify", "--data", "rec.csv", "--out", "out", cwd=tmp_path)
    assert_refused(proc, "--urdf")


def test_a_push_the_record_does_not_name_is_refused_naming_its_time(case, tmp_path):
    """1 N·m on joint 1 from 2.0 to 2.5 s that the recorded torque does not show (as a contact
    would): the residual of the fit names a span inside it, and nothing is written."""
    rec = case["rec_record"]
    tau = rec.tau.copy()
    tau[2000:2500, 0] += 1.0
    _write(tmp_path, "pushed.csv", ForceRecord(t=rec.t, q=rec.q, tau=tau, dt=rec.dt))
    proc = run_itogen("identify", "--urdf", case["folder"] / "cad.urdf", "--data", "pushed.csv",
                      "--method", "wls", "--out", "out", cwd=tmp_path)
    assert_refused(proc, "leaves the model's fit", "cut those spans out")
    start = float(proc.stderr.split(" at ", 1)[1].split("–")[0])
    assert 1.95 <= start <= 2.5
    assert not (tmp_path / "out").exists()


def test_the_records_of_free_motion_show_no_residual_span(case):
    from itogen.runtime.identification.identify import residual_spans

    for name in ("rec_record", "val_record"):
        assert residual_spans(case["cad"], case[name]) == []
