"""``itogen force`` as a user runs it: a record written as docs/force.md says (from a DOP853
simulation of the double pendulum URDF with a stepped τ_ext and noisy encoders), force.csv's
columns, the summary's errors against the truth, and bad records refused in one line."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from itogen.runtime.force.record import ForceRecord, write_force_record
from itogen.runtime.force.run import TUNE_K_O
from tests.core.test_records import assert_refused
from tests.helpers import robot_urdf, run_itogen
from tests.symbolic.force_records import assert_beats_the_tuned_observer, stepped_record

PENDULUM = robot_urdf("double_pendulum")
SIGMA_Q = 1e-4


@pytest.fixture(scope="module", autouse=True)
def pendulum_generated():
    """The pendulum's code generated into the session cache before any command runs, so that
    a refusal is the command's one line, not the first use's progress."""
    import itogen
    from itogen.runtime.core.urdf import generated_for_urdf

    folder = generated_for_urdf(PENDULUM, quiet=True)
    itogen.load(str(folder))                 # and its core compiled
    return folder


@pytest.fixture(scope="module")
def record_file(tmp_path_factory):
    ws, t, q, qd, tau, ext = stepped_record(duration=1.2)
    z = q + SIGMA_Q * np.random.default_rng(3).standard_normal(q.shape)
    path = tmp_path_factory.mktemp("force") / "rec.csv"
    write_force_record(path, ForceRecord(t=t, q=z, tau=tau, dt=1e-3, tau_ext=ext),
                       ["joint1", "joint2"])
    return path


@pytest.fixture(scope="module")
def result(record_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("force-out")
    proc = run_itogen("force", "--urdf", PENDULUM, "--data", record_file, "--sigma-q", SIGMA_Q,
                  "--tune", "--out", out, "--json", cwd=out, timeout=900)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout), out


def test_force_csv_has_every_estimator_and_its_sigma(result):
    summary, out = result
    with open(out / "force.csv") as f:
        header = next(csv.reader(f))
    expected = ["t"]
    for name in ("ekf", "smoother", "mo_ekf", "mo_diff", "online"):
        for j in (1, 2):
            expected.append(f"{name}_tau_{j}")
            if name in ("ekf", "smoother", "online"):
                expected.append(f"{name}_sigma_{j}")
    assert header == [*expected, "contact"]
    data = np.loadtxt(out / "force.csv", delimiter=",", skiprows=1)
    assert data.shape == (summary["samples"], len(expected) + 1) and np.all(np.isfinite(data))
    assert set(np.unique(data[:, -1])) <= {0.0, 1.0}
    assert (out / "force.png").stat().st_size > 10_000
    assert (out / "force_lag.png").stat().st_size > 10_000       # the record has its truth


def test_the_stochastic_estimates_beat_the_momentum_observers(result):
    """Against the record's truth, from 0.1 s on: in contact the smoother beats the EKF, which
    beats both momentum observers, each at its best K_O (and cutoff) on this truth; in free
    motion both beat the field's practice, the observer on differenced encoders. (At the
    default K_O = 25 the observer on the EKF's own velocity is quieter in free motion — 0.0029
    against the EKF's 0.011 N·m measured — and pays for it with its lag in contact; tuned for
    contact it picks K_O = 100 and is as noisy as the EKF.) The smoother's band covers the
    truth; the χ² detector finds the contact at once and stays quiet before it."""
    summary, _ = result
    errors = {k: summary["errors"][k] for k in ("ekf", "smoother", "mo_ekf", "mo_diff")}
    assert summary["errors"]["from_t"] == pytest.approx(0.1)
    contact = {name: errors[name]["relative_rms_contact"] for name in errors}
    free = {name: errors[name]["rms_false_force_free"] for name in errors}
    assert contact["smoother"] < contact["ekf"] < min(contact["mo_ekf"], contact["mo_diff"])
    assert max(free["smoother"], free["ekf"]) < free["mo_diff"], free
    assert errors["smoother"]["coverage_2sigma"] >= 0.9, errors["smoother"]
    assert summary["levels"]["estimated"] == ["sigma_w", "sigma_f"]
    assert summary["levels"]["sigma_q"] == SIGMA_Q
    delay = errors["ekf"]["detection_delay_s"]
    assert len(delay) == 1 and delay[0] is not None and delay[0] < 0.05, delay
    assert errors["ekf"]["false_alarm_rate_free"] <= 0.01, errors["ekf"]


def test_against_the_best_tuned_momentum_observer(result):
    """The yardstick on this record: the momentum observer on differenced encoders at
    its best K_O and cutoff on the truth (measured: K_O 50, 50 Hz). Measured ratios: EKF 0.53
    in contact; smoother 0.20 in contact and 0.36 of its free-motion false force. The
    smoother's 2σ band covers the truth at 0.994 (the EKF's at 0.995): never overconfident,
    and wider than a calibrated band's 0.954 on this truth — a step and a slow sine, smoother
    than the random walk the filter assumes, in contact for 58 % of the record (more than the
    model-error floor's median assumes free); the goal's 0.99 upper bound is not met here."""
    summary, _ = result
    assert summary["momentum_observer"]["tuned_on_truth"]
    assert summary["momentum_observer"]["mo_diff"]["K_O"] in TUNE_K_O
    assert_beats_the_tuned_observer(summary["errors"], ekf_contact=0.9)
    assert summary["errors"]["ekf"]["coverage_2sigma"] >= 0.90


def test_sigma_f_is_fitted_per_joint_with_its_crlb(result):
    """σ_f per joint, each with a CRLB; the joint whose τ_ext moves more (joint 1: a step of
    0.3 and a sine; joint 2: a step of 0.2) is given the larger σ_f (measured 0.39 and 0.20)."""
    levels = result[0]["levels"]
    assert len(levels["sigma_f"]) == 2 and levels["sigma_f"][0] > levels["sigma_f"][1]
    assert all(v is not None and 0 < v < 0.5 for v in levels["crlb_relative_std"]["sigma_f"])


def test_tune_needs_the_truth(tmp_path):
    rows = [[k * 1e-3, 0, 0, 0, 0] for k in range(5)]
    path = _write(tmp_path / "plain.csv", ["t", "q_1", "q_2", "tau_1", "tau_2"], rows)
    proc = run_itogen("force", "--urdf", PENDULUM, "--data", path, "--tune", cwd=tmp_path)
    assert_refused(proc, "--tune needs a record with its truth")


def _write(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(map(str, r)) for r in rows)
                    + "\n")
    return path


@pytest.mark.parametrize(("header", "rows", "needles"), [
    (["t", "q_1", "tau_1", "tau_2"], [[0, 0, 0, 0]] * 5, ["header must hold", "q_2"]),
    (["t", "q_joint1", "q_elbow", "tau_joint1", "tau_elbow"], [[0, 0, 0, 0, 0]] * 5,
     ["elbow not among the robot's joints", "joint1, joint2"]),
    (["t", "q_1", "q_2", "tau_1", "tau_2"], [[0.0, 0, 0, 0, 0], [0.002, 0, 0, 0, 0],
                                              [0.001, 0, 0, 0, 0]], ["time does not increase"]),
    (["t", "q_1", "q_2", "tau_1", "tau_2"], [[k * 1e-3, 0, "nan", 0, 0] for k in range(5)],
     ["non-finite value in q_2", "row 2"]),
    (["t", "q_1", "q_2", "tau_1", "tau_2"], [[0, 0, 0, 0]] * 5, ["row 2 has 4 fields"]),
    (["t", "q_1", "q_2", "tau_1", "tau_2"],
     [[k * 1e-3 + (2e-4 if k == 3 else 0.0), 0, 0, 0, 0] for k in range(8)],
     ["sampling is not uniform", "2 of 7 steps jitter", "by up to 0.0002 s (20.0% of a step",
      "resample"]),
], ids=["missing_column", "unknown_joint", "time_back", "nan", "ragged", "jitter"])
def test_a_bad_record_is_refused_in_one_line(tmp_path, header, rows, needles):
    path = _write(tmp_path / "bad.csv", header, rows)
    proc = run_itogen("force", "--urdf", PENDULUM, "--data", path, cwd=tmp_path, timeout=600)
    assert_refused(proc, "bad.csv", *needles)


def test_columns_by_joint_name_in_any_order_read_as_by_index(record_file, tmp_path):
    from itogen.runtime.force.record import read_force_record

    data = np.loadtxt(record_file, delimiter=",", skiprows=1)
    names = ["t", "q_joint1", "q_joint2", "tau_joint1", "tau_joint2", "tau_ext_joint1",
             "tau_ext_joint2"]
    order = [0, 3, 1, 4, 2, 6, 5]
    np.savetxt(tmp_path / "named.csv", data[:, order], delimiter=",",
               header=",".join(names[i] for i in order), comments="", fmt="%.17g")
    a = read_force_record(record_file, ["joint1", "joint2"])
    b = read_force_record(tmp_path / "named.csv", ["joint1", "joint2"])
    for key in ("t", "q", "tau", "tau_ext"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))


def test_text_summary_names_levels_contact_and_errors(result):
    from itogen.runtime.force.command import force_text as _force_text
    from itogen.runtime.force.result import ForceResult

    text = _force_text(ForceResult(**result[0]))         # the object of the JSON it printed
    assert "noise levels (estimated: sigma_w, sigma_f)" in text
    assert f"contact (χ², α = 0.001): EKF {len(result[0]['contact']['ekf'])} intervals" in text
    assert "friction: the robot declares no Coulomb friction" in text
    assert "model error floor in free motion (in each σ band) [N·m]: ekf [" in text
    narrowed = any(v < 1 for scale in result[0]["band_scale"].values() for v in scale)
    assert ("σ scale where the filter's band was wider" in text) == narrowed
    assert "against the record's truth, from t = 0.1 s:" in text
    assert all(f"  {name}: rms_false_force_free" in text
               for name in ("ekf", "smoother", "mo_ekf", "mo_diff"))


def test_force_at_a_link_from_its_jacobian(tmp_path):
    """asr_twodof's Tip pushed by a constant world force from 0.4 s: ``--link Tip`` gives the
    force at the link's origin (least-norm: the part of f its two joints can feel,
    (J_vᵀ)⁺J_vᵀ f) with its σ. The arm swings through 4 rad, near singular poses where
    (J_vᵀ)⁺ magnifies τ̂'s error: at 5 N the smoother's force is 6.7 % off (its τ̂ 4.5 %), at
    0.5 N 79 % (τ̂ 5.6 %)."""
    from tests.symbolic.force_records import pushed_record

    urdf = robot_urdf("asr_twodof")
    f_true = np.array([4.0, 0.0, -3.0])
    ws, t, q, qd, tau, ext, Jv = pushed_record(urdf, "Tip", f_true, duration=1.0)
    z = q + SIGMA_Q * np.random.default_rng(5).standard_normal(q.shape)
    rec = tmp_path / "pushed.csv"
    write_force_record(rec, ForceRecord(t=t, q=z, tau=tau, dt=1e-3, tau_ext=ext),
                       list(ws.model.joint_labels))
    proc = run_itogen("force", "--urdf", urdf, "--data", rec, "--sigma-q", SIGMA_Q, "--link",
                  "Tip", "--out", tmp_path / "out", "--json", cwd=tmp_path, timeout=900)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["link"] == "Tip"
    with open(tmp_path / "out" / "force.csv") as f:
        header = next(csv.reader(f))
    for axis in "xyz":
        assert f"smoother_force_{axis}" in header and f"smoother_force_sigma_{axis}" in header
        assert f"mo_diff_force_{axis}" in header and f"mo_diff_force_sigma_{axis}" not in header
    data = np.loadtxt(tmp_path / "out" / "force.csv", delimiter=",", skiprows=1)
    got = data[:, [header.index(f"smoother_force_{a}") for a in "xyz"]]
    sigma = data[:, [header.index(f"smoother_force_sigma_{a}") for a in "xyz"]]
    felt = np.array([np.linalg.pinv(J.T) @ (J.T @ f_true) for J in Jv])
    contact = t > 0.5
    err = np.sqrt(np.mean((got[contact] - felt[contact]) ** 2))
    assert err < 0.1 * np.sqrt(np.mean(felt[contact] ** 2)), err
    assert np.all(np.isfinite(sigma)) and np.mean(
        np.abs(got[contact] - felt[contact]) <= 2 * sigma[contact] + 1e-9) >= 0.9
    unknown = run_itogen("force", "--urdf", urdf, "--data", rec, "--link", "Hand", cwd=tmp_path)
    assert_refused(unknown, "no link 'Hand'", "Tip")


@pytest.mark.slow
def test_a_six_joint_arm_under_control(tmp_path):
    """UR5 under computed-torque control, tool0 pushed down by 20 N for 0.7 s (σ_f per joint
    and σ_w fitted, 38 s). Measured: relative contact error EKF 0.155, smoother 0.063, the
    momentum observer on differences tuned on the truth 0.189 (EKF 0.82 of it, smoother
    0.33); free-motion false force 0.90 / 0.35 / 1.26 N·m; 2σ coverage 0.976 / 0.984; false
    alarms in free motion 2.1 % / 2.0 % (the goal is 1 %: not met here); detection 12 ms.
    (With one σ_f for every joint, before: EKF 0.99 of the observer.)"""
    from tests.symbolic.force_records import controlled_pushed_record

    urdf = robot_urdf("ur5_robot")
    ws, t, z, tau, ext = controlled_pushed_record(urdf, "tool0", [0.0, 0.0, -20.0])
    rec = tmp_path / "ur5.csv"
    write_force_record(rec, ForceRecord(t=t, q=z, tau=tau, dt=1e-3, tau_ext=ext),
                       list(ws.model.joint_labels))
    proc = run_itogen("force", "--urdf", urdf, "--data", rec, "--sigma-q", SIGMA_Q, "--tune",
                  "--json", cwd=tmp_path, timeout=1800)
    assert proc.returncode == 0, proc.stderr
    errors = json.loads(proc.stdout)["errors"]
    assert_beats_the_tuned_observer(errors, ekf_contact=1.05)
    assert errors["smoother"]["coverage_2sigma"] <= 0.99, errors["smoother"]


def write_bag(folder, record: ForceRecord, joints, *, storage="sqlite3", jitter=0.0,
              extra_joint=True, seed=0):
    """A rosbag2 of sensor_msgs/JointState on /joint_states, one message per sample (stamps
    jittered by ``jitter`` of a step), with an extra joint the robot does not have, its
    joints in reverse order: what a driver's bag looks like."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    JointState = store.types["sensor_msgs/msg/JointState"]
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    rng = np.random.default_rng(seed)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    names = ([*joints[::-1], "gripper"] if extra_joint else joints[::-1])
    with Writer(folder, version=8, storage_plugin=plugin) as writer:
        conn = writer.add_connection("/joint_states", JointState.__msgtype__, typestore=store)
        for k, t in enumerate(record.t + 100.0):
            if 0 < k < record.t.size - 1:              # the ends on time: the rate is known
                t = t + jitter * record.dt * rng.uniform(-1, 1)
            sec, nanosec = int(t), int(round((t - int(t)) * 1e9))
            pos = np.r_[record.q[k][::-1], [0.0] * extra_joint]
            eff = np.r_[record.tau[k][::-1], [0.0] * extra_joint]
            msg = JointState(header=Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=""),
                             name=names, position=pos, velocity=np.zeros(len(names)),
                             effort=eff)
            writer.write(conn, int(t * 1e9), store.serialize_cdr(msg, JointState.__msgtype__))
    return folder


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_a_ros2_bag_of_joint_states_reads_as_the_csv(record_file, tmp_path, storage):
    """Joints matched by name (a driver's order, an extra gripper joint ignored); stamps with
    1 % jitter resampled onto the uniform grid, within the interpolation's error."""
    from itogen.runtime.force.bag import read_joint_state_bag
    from itogen.runtime.force.record import read_force_record

    joints = ["joint1", "joint2"]
    rec = read_force_record(record_file, joints)
    exact, info = read_joint_state_bag(write_bag(tmp_path / "exact", rec, joints,
                                                 storage=storage), joints)
    assert not info["resampled"] and info["messages"] == rec.t.size
    np.testing.assert_allclose(exact.q, rec.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(exact.tau, rec.tau, rtol=0, atol=1e-12)
    assert exact.dt == pytest.approx(1e-3, rel=1e-6)
    jittered, info = read_joint_state_bag(write_bag(tmp_path / "jitter", rec, joints,
                                                    storage=storage, jitter=0.01), joints)
    assert info["resampled"] and info["max_jitter_s"] <= 2.1e-5
    m = min(jittered.t.size, rec.t.size)
    step = np.abs(np.diff(rec.q, axis=0)).max()
    assert np.abs(jittered.q[:m] - rec.q[:m]).max() <= 0.03 * step + 1e-12


def test_a_bag_without_the_robots_joints_is_refused(record_file, tmp_path):
    from itogen.runtime.force.record import read_force_record

    rec = read_force_record(record_file, ["joint1", "joint2"])
    bag = write_bag(tmp_path / "other", rec, ["shoulder", "elbow"], extra_joint=False)
    proc = run_itogen("force", "--urdf", PENDULUM, "--data", bag, cwd=tmp_path)
    assert_refused(proc, "/joint_states has no joint joint1, joint2", "shoulder")


@pytest.mark.parametrize("args, needle", [
    (["--alpha", "2"], "--alpha is a false-alarm probability per sample, between 0 and 1"),
    (["--k-o", "0"], "--k-o must be a positive number [1/s]"),
    (["--tune"], "--tune needs a record with its truth"),
    (["--lag=-20ms"], "--lag is a duration ≥ 0 such as 20ms, 0.02s or 0, not '-20ms'"),
    (["--lag", "soon"], "--lag is a duration ≥ 0 such as 20ms, 0.02s or 0, not 'soon'"),
], ids=["alpha", "k_o", "tune_without_truth", "negative_lag", "lag_not_a_duration"])
def test_options_and_record_are_checked_before_the_code_is_generated(tmp_path, args, needle):
    """``--alpha 2`` ran (χ² quantile NaN: no contact ever found); ``--tune`` on a record
    without its truth was refused only after the code was generated."""
    record = tmp_path / "rec.csv"
    record.write_text("t,q_1,q_2,tau_1,tau_2\n" + "".join(f"{k / 1000},0,0,0,0\n"
                                                          for k in range(5)))
    cache = tmp_path / "cache"
    proc = run_itogen("force", "--urdf", PENDULUM, "--data", record, *args, cwd=tmp_path,
                      env={"ITOGEN_CACHE_DIR": str(cache)}, timeout=120)
    assert_refused(proc, needle)
    assert not cache.exists(), "code was generated before the inputs were checked"


def test_the_online_estimate_sits_between_the_filter_and_the_smoother(result):
    """By lag: 0 is the EKF and the full smoother is the smoother, exactly; the contact error
    falls from the one to the other as the lag grows (a lag sees more of the record); at the
    default 20 ms the online columns are that row's, and the contact column is its χ² test."""
    summary, out = result
    errors = summary["errors"]
    rows = {row["lag_s"]: row for row in errors["by_lag"]}
    assert list(rows) == [0.0, 0.005, 0.01, 0.02, 0.05, None]
    for key in ("relative_rms_contact", "rms_false_force_free", "coverage_2sigma"):
        assert rows[0.0][key] == errors["ekf"][key]
        assert rows[None][key] == errors["smoother"][key]
        assert rows[0.02][key] == errors["online"][key]
    contact = [rows[lag]["relative_rms_contact"] for lag in rows]
    assert contact[-1] <= min(contact[1:-1]) and max(contact[1:-1]) <= contact[0]
    assert summary["contact"]["lag_s"] == 0.02
    data = np.loadtxt(out / "force.csv", delimiter=",", skiprows=1)
    t, flags = data[:, 0], data[:, -1].astype(bool)
    edges = np.flatnonzero(np.diff(np.r_[0, flags.astype(int), 0]))
    spans = [[t[a], t[b - 1]] for a, b in zip(edges[::2], edges[1::2])]
    assert np.allclose(spans, summary["contact"]["online"], atol=1e-9)
