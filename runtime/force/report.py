"""The report's section on the environment force at a real arm's link: for UR5 and Panda, the
contact scenario (``simulate --scenario contact``) and ``itogen force --tune`` on its record,
the five estimators side by side — (a) the EKF online, (b) the smoother, (c) the momentum
observer on the EKF's velocity, (d) the momentum observer on low-passed differences with K_O and
the cutoff tuned on the truth over a grid, (e) the online estimate 20 ms late. A quick run
does the same for the double pendulum on a shorter record. What it finds is kept as the
capability's results: a :class:`ForceOnArm` by arm."""

from __future__ import annotations

import dataclasses
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from itogen.runtime.force.result import ForceResult

if TYPE_CHECKING:
    from itogen.runtime.report.context import ReportContext

#: The arms of the section (packaged robots, :mod:`runtime.robots`), and the link that touches
#: the surface.
ARMS = (("ur5_robot", "wrist_3_link"), ("panda_arm", "panda_link7"))
#: A quick run's arm and record: the smallest packaged robot, whose code generates and compiles
#: in seconds (the two arms take ≈ 5 min), and one period of the reference in place of two.
QUICK_ARMS = (("double_pendulum", "link2"),)
QUICK_DURATION = 2.0      # [s]: one period of the default 0.5 Hz reference
#: The estimators' labels in the table.
LABELS = {"ekf": "(a) EKF online", "smoother": "(b) RTS smoother",
          "mo_ekf": "(c) momentum observer on the EKF's q̇",
          "mo_diff": "(d) momentum observer on low-passed differences",
          "online": "(e) online at a 20 ms lag (fixed-lag smoother)"}


@dataclass(frozen=True)
class ForceOnArm:
    """One arm in the contact scenario.

    Attributes
    ----------
    contact : dict
        ``itogen simulate --scenario contact``'s summary: the link, the surface, the samples,
        the share of them in contact and its intervals [s], the normal force [N].
    force : ForceResult
        ``itogen force --tune --link`` on that record (its summary: without the series).
    """

    contact: dict
    force: ForceResult


def force_on_arm(urdf: Path, link: str, *, law: str = "fixed",
                 duration: float | None = None) -> ForceOnArm:
    """The contact scenario's record of ``urdf`` with ``link`` pressing, and ``itogen force
    --tune --link`` on it. ``duration`` [s]: the record's length in place of the
    scenario's."""
    from itogen.runtime.control.contact import run_contact, write_contact
    from itogen.runtime.core.loader import read_manifest
    from itogen.runtime.core.scenario import scenario_and_model
    from itogen.runtime.core.urdf import link_kinematics_for
    from itogen.runtime.force.run import run_force

    scenario, model = scenario_and_model("contact", str(urdf))
    if duration is not None:
        scenario.data["duration"] = duration
    contact, result = run_contact(scenario, model, str(urdf), link, law)
    with tempfile.TemporaryDirectory(prefix="itogen-force-") as tmp:
        write_contact(contact, result, tmp, read_manifest(Path(model))["joint_names"])
        force = run_force(model, str(Path(tmp) / "contact.csv"), tune=True,
                          link=(link, str(link_kinematics_for(str(urdf), link))))
    return ForceOnArm(contact, dataclasses.replace(force, series=None))


def _fmt(v, digits: str = ".3g") -> str:
    return "—" if v is None else format(v, digits)


def _over(a, b):
    return None if a is None or not b else a / b


def force_table(runs: dict[str, ForceOnArm]) -> str:
    """One row per arm and estimator: contact error, free-motion false force, their ratios to
    (d), detection delay, false alarms, 2σ coverage."""
    rows = ["| arm | estimator | rel. RMS error in contact | RMS false force, free [N·m] | "
            "÷ (d) contact / free | detection delay [ms] | false alarms, free | "
            "2σ coverage |", "|---" * 8 + "|"]
    for arm, run in runs.items():
        errors = run.force.errors
        base = errors["mo_diff"]
        for name, label in LABELS.items():
            if name not in errors:                # a result from before the online estimate
                continue
            e = errors[name]
            ratio = " / ".join(_fmt(_over(e.get(k), base.get(k)), ".2f")
                               for k in ("relative_rms_contact", "rms_false_force_free"))
            delays = e.get("detection_delay_s")
            rows.append(
                f"| {arm} | {label} | {_fmt(e.get('relative_rms_contact'))} | "
                f"{_fmt(e.get('rms_false_force_free'))} | {ratio}"
                + " | " + ("—" if delays is None else ", ".join(
                    "missed" if d is None else f"{1e3 * d:.0f}" for d in delays))
                + f" | {_fmt(e.get('false_alarm_rate_free'), '.2%')} | "
                f"{_fmt(e.get('coverage_2sigma'))} |")
    return "\n".join(rows)


def section_force(report, ctx: ReportContext) -> None:
    """UR5 and Panda in the contact scenario; a quick run takes the double pendulum on a shorter
    record and says so."""
    from itogen.runtime.robots import robot_path

    quick = ctx.quick
    duration = QUICK_DURATION if quick else None
    runs = {name: force_on_arm(robot_path(name), link, duration=duration)
            for name, link in (QUICK_ARMS if quick else ARMS)}
    ctx.put("force", runs)
    heading = "Environment force at a link: " + (
        "the double pendulum (contact scenario, quick run)" if quick
        else "UR5 and Panda (contact scenario)")
    if not quick:
        report.add(heading, force_text(runs))
        return
    record = (f"the default scenario on a {QUICK_DURATION:g} s record, the link touching a "
              f"compliant plane")
    report.add(heading, _quick_note(runs) + force_text(runs, record=record))


def _quick_note(runs: dict[str, ForceOnArm]) -> str:
    """What a quick run's section took instead of the full run's arms and record, and what its
    contacts were (one period of the reference presses once; more contacts are bounces)."""
    notes, bounced = [], False
    for arm, run in runs.items():
        c = run.contact
        touches = len(c["contact_intervals_s"])
        bounced |= touches > 1
        notes.append(f"the packaged {arm}, whose `{c['link']}` touched the plane {touches} "
                     f"times ({c['contact_share']:.0%} of the samples)")
    return (f"*Quick run*: {'; '.join(notes)}, on a {QUICK_DURATION:g} s record, in place of "
            f"UR5 and Panda on the scenario's own record; `itogen reproduce` runs those. The "
            f"tuning grid and every other setting are the full run's."
            + (" The link bounces on the plane rather than pressing it (the double pendulum's "
               "`link2` frame is its elbow), so the table shows that the section runs end to "
               "end; what the estimators achieve on an arm is the full run's." if bounced
               else "") + "\n\n")


def force_text(runs: dict[str, ForceOnArm], *,
               record: str = "the default scenario, the link pressing a compliant plane "
                             "twice") -> str:
    """The section's text from :func:`force_on_arm`'s results by arm; ``record`` says what the
    simulator recorded."""
    lines = []
    for arm, run in runs.items():
        c, f = run.contact, run.force
        mo = f.momentum_observer
        lines.append(
            f"- **{arm}**: `{c['link']}` on the plane n = {c['surface']['normal']} "
            f"(k {c['surface']['stiffness']:g} N/m, b {c['surface']['damping']:g} N·s/m, "
            f"μ {c['surface']['friction']:g}), in contact {c['contact_share']:.0%} of "
            f"{c['samples']} samples, normal force up to {c['normal_force_N']['max']:.3g} N; "
            f"noise levels estimated: σ_q = {f.levels['sigma_q']:.3g} rad, σ_w = "
            f"{f.levels['sigma_w']:.3g} N·m·s^½; (c) at K_O = {mo['mo_ekf']['K_O']:g}/s, "
            f"(d) at K_O = {mo['mo_diff']['K_O']:g}/s and {mo['mo_diff']['cutoff_hz']:g} Hz; "
            f"noise fit {f.timings_s['noise_fit_s']:.0f} s.")
    return (
        "The simulator's contact record of each arm (`itogen simulate --urdf ARM --scenario "
        f"contact --link L --law fixed`: {record}; "
        "σ_v = 1e-5 rad, Σ_w = 0.01 I) and `itogen force --tune --link L` on it, every noise "
        "level estimated from the record. The goals: (a) ≤ 0.9 of (d) in contact, (b) ≤ 0.7 "
        "in contact and ≤ 0.5 in free motion, 2σ coverage 0.90–0.99, detection ≤ 20 ms, "
        "false alarms ≤ 1 %. Errors from t = 0.1 s.\n\n" + "\n".join(lines) + "\n\n"
        + force_table(runs))
