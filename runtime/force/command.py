"""``itogen force``: one arm's external joint torque τ_ext(t) from a record of its encoders and
commanded torques, each estimate with its σ, and contact found by a χ² test."""

from __future__ import annotations

import json
import sys
from typing import TYPE_CHECKING

from itogen.runtime.core.arguments import add_urdf, add_urdf_options, urdf_options
from itogen.runtime.core.errors import ItogenError

if TYPE_CHECKING:
    from itogen.runtime.force.result import ForceResult


def add_force(p) -> None:
    p.description = (
        "Estimate τ_ext(t) of one arm from a record of encoder positions and commanded torques: "
        "the EKF over [q; q̇; τ_ext] (online), the RTS smoother over it (offline), each with its "
        "σ, and the momentum observer on the EKF's velocity and on low-passed encoder "
        "differences. The noise levels are estimated from the record by maximum likelihood "
        "(σ_q too unless given); contact is a χ² test of τ̂_ext against its covariance. The "
        "record is a CSV t,q_1..q_n,tau_1..tau_n (manifest order; or q_<joint>, tau_<joint>), "
        "optionally with the truth tau_ext_1..n. (For the slave's gains and the random force "
        "of a master–slave record, thesis Ch. 6, see `itogen estimate`.)")
    g = p.add_mutually_exclusive_group(required=True)
    add_urdf(g)
    g.add_argument("--model", metavar="NAME", help="a generated model")
    add_urdf_options(p)
    p.add_argument("--data", required=True, metavar="FILE.csv|BAG",
                   help="a CSV record, or a ROS 2 bag (folder, .db3 or .mcap) of "
                        "sensor_msgs/JointState (position, effort; joints matched by name)")
    p.add_argument("--link", metavar="NAME",
                   help="with --urdf: also the force [N] at this link's origin that explains "
                        "τ̂_ext, f = (J_vᵀ)⁺ τ̂_ext, with its σ (force.csv's columns "
                        "<estimator>_force_x…z and <estimator>_force_sigma_x…z)")
    p.add_argument("--contact-link", metavar="LINK",
                   help="with --urdf: the unknown is the force [N, world axes] at a point of "
                        "this link, τ_ext = J_cᵀ f (3 unknowns, not one per joint); force.csv "
                        "gains contact_force_x…z and contact_force_sigma_x…z (online), its τ "
                        "columns are J_cᵀ f")
    p.add_argument("--contact-point", metavar="X,Y,Z",
                   help="with --contact-link: the point in the link's frame [m] (default: "
                        "its origin)")
    p.add_argument("--sigma-q", type=float, metavar="S",
                   help="the encoders' noise [rad] (default: estimated from the record)")
    p.add_argument("--k-o", type=float, default=25.0, metavar="K",
                   help="the momentum observers' gain K_O [1/s] (default: 25)")
    p.add_argument("--cutoff", type=float, default=20.0, metavar="HZ",
                   help="the low-pass of the differenced encoders [Hz] (default: 20)")
    p.add_argument("--tune", action="store_true",
                   help="with a record that has its truth: the momentum observers at their "
                        "best K_O and cutoff on it (a 7 × 6 grid), the yardstick of the others")
    p.add_argument("--no-friction", action="store_true",
                   help="leave the URDF's Coulomb friction (<dynamics friction>) in τ_ext "
                        "instead of taking f_c tanh(q̇/v_ε) off the commanded torque")
    p.add_argument("--alpha", type=float, default=1e-3,
                   help="the χ² contact test's false-alarm probability per sample "
                        "(default: 1e-3)")
    p.add_argument("--lag", default="20ms", metavar="DURATION",
                   help="the online estimate's lag: at each t, τ_ext from the data up to t + "
                        "lag (a fixed-lag smoother; 0 is the EKF), force.csv's online_tau_* "
                        "and online_sigma_*, and its χ² test the contact column (default: "
                        "20ms; e.g. 5ms, 0.05s, 0)")
    p.add_argument("--imm", action="store_true",
                   help="the filter of two modes, free motion and contact (an interacting "
                        "multiple model): τ_ext drifts slowly in one and fast in the other, "
                        "the modes' levels and dwell times fitted by maximum likelihood after "
                        "the noise levels (about 30 s more for a 7-joint arm's 4000 samples "
                        "on 2 cores); force.csv gains contact_probability; c-example --force "
                        "and itogen.force_observer take its levels")
    p.add_argument("--out", metavar="DIR",
                   help="write DIR/force.csv and DIR/force.png (and, with the truth, "
                        "DIR/force_lag.png: the error against the lag)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def run_force(args) -> int:
    from itogen.runtime.force import run as job
    from itogen.runtime.force.online import parse_lag

    model, link, data, lag, contact = args.model, None, args.data, parse_lag(args.lag), None
    job.check_options(sigma_q=args.sigma_q, K_O=args.k_o, cutoff=args.cutoff, alpha=args.alpha,
                      lag=lag)
    if args.imm and args.contact_link:
        # measured on 11 MuJoCo records: with a contact link the two modes' σ band and χ²
        # test went wrong (docs/force.md)
        raise ItogenError("--imm takes the joint torques' observer, not --contact-link: with a "
                          "contact link the two modes' σ band and contact test came out wrong "
                          "(docs/force.md, 'Two modes')")
    if args.urdf:
        from itogen.runtime.core.urdf import (
            generated_for_urdf,
            link_kinematics_for,
            urdf_joint_names,
        )

        # every input is checked before the code is generated: the record, and --tune's need
        data = job.read_input(args.data, urdf_joint_names(args.urdf, **urdf_options(args)))
        if args.tune and data[0].tau_ext is None:
            raise ItogenError.naming("{tune} needs a record with its truth (columns "
                                     f"tau_ext_…); {args.data} has none")
        point = _contact_point(args) if args.contact_link else None
        model = str(generated_for_urdf(args.urdf, **urdf_options(args)))
        if args.contact_link:
            contact = _contact_link(args, point)
        if args.link:
            link = (args.link, str(link_kinematics_for(args.urdf, args.link,
                                                       **urdf_options(args))))
    else:
        urdf_options(args)                              # --lock without --urdf: refused
        for flag in ("link", "contact_link"):
            if getattr(args, flag):
                raise ItogenError(f"--{flag.replace('_', '-')} needs --urdf PATH (the links "
                                  "are the URDF's)")
    if args.contact_point is not None and not args.contact_link:
        raise ItogenError("--contact-point needs --contact-link LINK")
    result = job.run_force(model, data, sigma_q=args.sigma_q, K_O=args.k_o,
                           cutoff=args.cutoff, alpha=args.alpha, link=link, tune=args.tune,
                           friction=not args.no_friction, lag=lag, contact=contact,
                           imm=args.imm)
    if args.out:
        for path in job.write_outputs(result, args.out):
            print(f"wrote {path}", file=sys.stderr)
    print(json.dumps(result.as_dict(), indent=2, allow_nan=False) if args.json
          else force_text(result))
    return 0


def _contact_point(args) -> tuple[float, float, float]:
    """``--contact-point``, and ``--contact-link`` checked against the URDF's links (before any
    code is generated)."""
    import xml.etree.ElementTree as ET

    from itogen.runtime.force.contact_link import parse_point

    links = [e.get("name") for e in ET.parse(args.urdf).getroot().iter("link")]
    if args.contact_link not in links:
        raise ItogenError(f"--contact-link {args.contact_link}: no such link in {args.urdf}; "
                          f"its links: {', '.join(links)}")
    return parse_point(args.contact_point)


def _contact_link(args, point):
    """The contact link at ``point``, with its compiled step, likelihood and J_c."""
    from itogen.runtime.core.urdf import contact_link_library
    from itogen.runtime.force.contact_link import ContactLink

    return ContactLink(args.contact_link, point, str(contact_link_library(
        args.urdf, args.contact_link, **urdf_options(args))))


def _friction_text(friction: dict) -> str:
    if not friction["declared"]:
        return "friction: the robot declares no Coulomb friction"
    values = ", ".join(f"{v:g}" for v in friction["declared"])
    if not friction["modelled"]:
        return f"friction: declared [{values}] N·m, left in τ_ext (--no-friction)"
    return (f"friction: declared [{values}] N·m, taken off as f_c tanh(q̇/v_ε), v_ε = "
            f"{friction['v_eps']:.3g} rad/s")


def _lag_name(lag_s: float | None) -> str:
    return "full smoother" if lag_s is None else f"{1e3 * lag_s:g} ms"


def _times(spans: list, shown: int = 4) -> str:
    """The first ``shown`` intervals' times, ``: 1.2–2.4 s, …``."""
    if not spans:
        return ""
    text = ", ".join(f"{a:.3g}–{b:.3g} s" for a, b in spans[:shown])
    return ": " + text + (f", … ({len(spans) - shown} more)" if len(spans) > shown else "")


def _modes_text(modes: dict | None) -> list[str]:
    """The IMM's fitted modes, in a line (none without ``--imm``)."""
    if modes is None:
        return []
    return [f"modes (fitted, log-likelihood +{modes['log_likelihood_gain']:.4g} over one): σ_f × "
            f"{modes['free_scale']:.3g} free, × {modes['contact_scale']:.3g} in contact; mean "
            f"dwell {modes['free_dwell_s']:.3g} s free, {1e3 * modes['contact_dwell_s']:.3g} ms "
            "in contact"]


def _scale_text(scales: dict | None) -> list[str]:
    """The σ scales of the bands, where one narrows (1 everywhere: no line)."""
    if not scales or all(v == 1 for scale in scales.values() for v in scale):
        return []
    return ["σ scale where the filter's band was wider than its error in free motion: "
            + "; ".join(f"{name} [" + ", ".join(f"{v:.2g}" for v in scale) + "]"
                        for name, scale in scales.items())]


def force_text(result: ForceResult) -> str:
    """The terminal text of ``itogen force``."""
    lv = result.levels
    f = lv["sigma_f"]
    f = (f"{f:.3g}" if isinstance(f, float) else
         "[" + ", ".join(f"{v:.3g}" for v in f) + "] (per joint)")
    lines = [f"{result.model}: τ_ext from {result.samples} samples (dt = {result.dt:g} s)",
             f"noise levels (estimated: {', '.join(lv['estimated'])}): σ_q = {lv['sigma_q']:.3g} "
             f"rad, σ_w = {lv['sigma_w']:.3g} N·m·s^½, σ_f = {f} N·m·s^-½",
             _friction_text(result.friction),
             *_modes_text(lv.get("modes")),
             "model error floor in free motion (in each σ band) [N·m]: " + "; ".join(
                 f"{name} [" + ", ".join(f"{v:.2g}" for v in floor) + "]"
                 for name, floor in result.model_error_floor.items()),
             *_scale_text(result.band_scale),
             f"contact (χ², α = {result.contact['alpha']:g}): EKF "
             f"{len(result.contact['ekf'])} intervals, smoother "
             f"{len(result.contact['smoother'])}, online (lag "
             f"{1e3 * result.contact['lag_s']:g} ms) {len(result.contact['online'])}"
             + _times(result.contact["online"])]
    errors = result.errors
    if errors:
        lines.append(f"against the record's truth, from t = {errors['from_t']:g} s:")
    for name, entry in (errors or {}).items():
        if isinstance(entry, dict) and name != "against_mo_diff":
            parts = [f"{k} {v:.3g}" for k, v in entry.items() if isinstance(v, float)]
            lines.append(f"  {name}: " + ", ".join(parts))
    for name, entry in (errors or {}).get("against_mo_diff", {}).items():
        lines.append(f"  {name} / mo_diff: " + ", ".join(f"{k} {v:.2f}" for k, v in entry.items()))
    for key in ("relative_rms_contact", "rms_false_force_free"):
        rows = [r for r in (errors or {}).get("by_lag", []) if r.get(key) is not None]
        if rows:
            lines.append(f"  online {key} by lag: " + ", ".join(
                f"{_lag_name(r['lag_s'])} {r[key]:.3g}" for r in rows))
    return "\n".join(lines)
