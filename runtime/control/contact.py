"""The contact scenario: the closed loop of ``itogen simulate`` with one link touching a compliant
surface, and the record it makes — encoders, commanded torques and the true τ_ext — in the
format ``itogen force --data`` reads.

Per sample: z = q + σ_v v, the generated control step (the scenario's law and observer), then
the contact plant (:func:`symbolic.force.contact_plant.contact_plant_function`, serialized per link)
over the sample with that torque held. The surface, unless the scenario places it, is a plane
across the link's reference path: normal along the world axis on which the path ranges most,
on the side away from where the path starts, at a ``press`` share of that range from the path's
far end, so the reference dips into it and leaves it again once per period — the arm presses,
is held by the surface, and lifts off.
"""

from __future__ import annotations

import numpy as np

from itogen.runtime.control.simulate import _rows as rows
from itogen.runtime.control.simulate import initial_state, loop_suffix
from itogen.runtime.core.errors import ItogenError
from itogen.runtime.core.loader import GeneratedModel
from itogen.runtime.core.scenario import Scenario
from itogen.runtime.core.scenario_schema import joint_matrix

AXES = {"x": 0, "y": 1, "z": 2}


def place_surface(kinematics, x_d: np.ndarray, contact: dict) -> tuple[np.ndarray, dict]:
    """The packed surface (normal, offset, stiffness, damping, friction, v_eps) and how it was
    placed: ``contact["axis"]`` ("auto" or x, y, z, -x, -y, -z: the normal's direction),
    ``press``: the share of the link's reference range along it that lies in the surface."""
    path = np.asarray(kinematics.map(x_d.shape[1])(x_d[:x_d.shape[0] // 2])[1])   # 3 × K
    axis = contact["axis"]
    if axis == "auto":              # the surface on the side away from where the path starts
        index = int(np.argmax(np.ptp(path, axis=1)))
        row = path[index]
        sign = 1.0 if row[0] - row.min() >= row.max() - row[0] else -1.0
    else:
        index, sign = AXES[axis.lstrip("-")], -1.0 if axis.startswith("-") else 1.0
    normal = np.zeros(3)
    normal[index] = sign
    along = normal @ path
    span = float(np.ptp(along))
    if span < 1e-6:
        raise ItogenError(f"the link's reference path does not move along "
                          f"{'xyz'[index]} ({span:.2g} m): no surface to press; choose "
                          f"another contact axis or reference")
    offset = float(along.min() + contact["press"] * span)
    surface = np.r_[normal, offset, contact["stiffness"], contact["damping"],
                    contact["friction"], contact["v_eps"]]
    return surface, {"normal": normal.tolist(), "offset_m": offset, "path_span_m": span}


def simulate_contact(gen: GeneratedModel, scenario: Scenario, law: str, plant, kinematics, *,
                     seed: int = 0, observer: str | None = None) -> dict:
    """One run of the contact scenario. ``plant``: the link's ``contact_plant_step``,
    ``kinematics``: its ``link_kinematics`` (CasADi Functions). Returns the series (``t``,
    ``x``, ``z``, ``tau``, ``tau_ext``, ``force``, ``depth``, ``x_d``) and ``surface``."""
    data, n, lay = scenario.data, gen.n, gen.manifest["layouts"]
    suffix = loop_suffix(gen, law, observer or data["observer"])
    step = gen.fast(f"control_step_{suffix}")
    K, dt, n_sub = scenario.n_samples, data["dt"], lay["n_sub"]
    t = np.arange(K) * dt
    x_d, qddot_d = scenario.reference(t)
    surface, placed = place_surface(kinematics, x_d, data["contact"])
    rng = np.random.default_rng(seed)
    v, w = rng.standard_normal((n, K)), rng.standard_normal((n * n_sub, K))
    ctrl, theta = scenario.ctrl_vector(lay["ctrl"], n), gen.theta_nominal
    sigma_w, sigma_a = joint_matrix(data["sigma_w"], n), float(data["sigma_a"])
    parts = rows(initial_state(gen, scenario, x_d[:, 0]), lay["loop_state"])
    x, x_hat, P = parts["x"], parts["x_hat"], parts["P"].reshape(2 * n, 2 * n, order="F")
    aux, tau_prev, K_prev = parts["aux"], parts["tau_prev"], parts["K_prev"].reshape(
        n, 2 * n, order="F")
    out = {key: np.empty((size, K)) for key, size in (("x", 2 * n), ("z", n), ("tau", n),
                                                      ("tau_ext", n), ("force", 3),
                                                      ("depth", 1))}
    samples = K
    for k in range(K):
        z = x[:n] + np.sqrt(data["r_var"]) * v[:, k]
        c = step(z=z, x_hat=x_hat, P=P, aux=aux, x_d=x_d[:, k], qddot_d=qddot_d[:, k],
                 tau_prev=tau_prev, K_prev=K_prev, ctrl=ctrl, theta=theta)
        tau = np.asarray(c["tau"]).ravel()
        p = plant(x=x, tau=tau, w=w[:, k].reshape(n, n_sub, order="F"), dt=dt,
                  sigma_w=sigma_w, sigma_a=sigma_a, theta=theta, surface=surface)
        for key, value in (("x", x), ("z", z), ("tau", tau), ("tau_ext", p["tau_ext"]),
                           ("force", p["force"]), ("depth", p["depth"])):
            out[key][:, k] = np.asarray(value).ravel()
        x = np.asarray(p["x_next"]).ravel()
        if not np.all(np.isfinite(x)):
            samples = k + 1
            break
        x_hat, P = np.asarray(c["x_next"]).ravel(), np.asarray(c["P_next"])
        aux, tau_prev = np.asarray(c["aux_next"]).ravel(), tau
        K_prev = np.hstack([np.asarray(c["Kp"]), np.asarray(c["Kd"])])
    series = {key: value[:, :samples] for key, value in out.items()}
    series.update(t=t[:samples], x_d=x_d[:, :samples])
    return {"series": series, "surface": placed, "diverged": samples < K}


def contact_summary(result: dict, scenario: Scenario, law: str, link: str) -> dict:
    """What ``simulate --json`` prints of a contact run: the surface, the intervals in contact
    (where it pushes: the record's τ_ext ≠ 0), the force, and the tracking error in and out of
    contact."""
    s, c = result["series"], scenario.data["contact"]
    n = s["z"].shape[0]
    normal = np.asarray(result["surface"]["normal"]) @ s["force"]
    touching = normal > 0            # the surface pushes (in it and not leaving it faster
    #                                  than its spring extends: f_n cut at 0)
    err = s["x"][:n] - s["x_d"][:n]

    def rms(mask):
        return float(np.sqrt(np.mean(err[:, mask] ** 2))) if mask.any() else None

    edges = np.flatnonzero(np.diff(np.r_[0, touching.astype(int), 0]))
    spans = [[float(s["t"][a]), float(s["t"][b - 1])] for a, b in zip(edges[::2], edges[1::2])]
    return {
        "scenario": scenario.name, "law": law, "link": link, "samples": int(s["t"].size),
        "dt": scenario.data["dt"], "diverged": result["diverged"],
        "surface": {**result["surface"], **{k: c[k] for k in ("stiffness", "damping",
                                                               "friction", "v_eps", "press")}},
        "contact_intervals_s": spans,
        "contact_share": float(touching.mean()),
        "normal_force_N": {"max": float(normal.max()),
                           "mean_in_contact": float(normal[touching].mean())
                           if touching.any() else None},
        "max_abs_tau_ext": np.abs(s["tau_ext"]).max(axis=1).tolist(),
        "rms_tracking_rad": {"in_contact": rms(touching), "free": rms(~touching)},
    }


def run_contact(scenario: Scenario, model: str, urdf: str, link: str | None, law: str, *,
                seed: int = 0, observer: str | None = None, urdf_options: dict | None = None
                ) -> tuple[dict, dict]:
    """The contact scenario on a URDF's model: (summary, result) of :func:`simulate_contact`
    with the link's plant and kinematics made (once, cached) for ``link``."""
    import casadi as ca

    from itogen.runtime.core.loader import load
    from itogen.runtime.core.urdf import contact_plant_for, link_kinematics_for

    if link is None:
        raise ItogenError.naming("the contact scenario needs {link} NAME: the link that "
                                 "touches the surface")
    options = urdf_options or {}
    kinematics = ca.Function.load(str(link_kinematics_for(urdf, link, **options)))
    plant = ca.Function.load(str(contact_plant_for(urdf, link, **options)))
    gen = load(model)
    result = simulate_contact(gen, scenario, law, plant, kinematics, seed=seed,
                              observer=observer)
    summary = contact_summary(result, scenario, law, link)
    summary["seed"] = seed
    return summary, result


def write_contact(summary: dict, result: dict, out, joints: list[str]) -> list:
    """DIR/contact.csv (the record: t, q_i, tau_i, tau_ext_i — encoders as measured, torques as
    commanded, τ_ext as the surface applied it), DIR/contact.png and DIR/summary.json."""
    import json
    from pathlib import Path

    from itogen.runtime.control.plots import plot_contact
    from itogen.runtime.force.record import ForceRecord, write_force_record

    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    s = result["series"]
    record = ForceRecord(t=s["t"], q=s["z"].T, tau=s["tau"].T, dt=summary["dt"],
                         tau_ext=s["tau_ext"].T)
    paths = [write_force_record(folder / "contact.csv", record, joints)]
    paths.append(plot_contact(summary, s, folder / "contact.png", joints))
    (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return [*paths, folder / "summary.json"]


def format_contact(summary: dict) -> str:
    """The text ``simulate`` prints of a contact run."""
    spans = ", ".join(f"{a:.2f}–{b:.2f} s" for a, b in summary["contact_intervals_s"])
    force, track = summary["normal_force_N"], summary["rms_tracking_rad"]
    mean = force["mean_in_contact"]
    lines = [
        f"contact / {summary['law']}: {summary['link']} on the plane n = "
        f"{summary['surface']['normal']}, d = {summary['surface']['offset_m']:.4f} m "
        f"(k {summary['surface']['stiffness']:g} N/m, b {summary['surface']['damping']:g} "
        f"N·s/m, μ {summary['surface']['friction']:g})",
        f"  in contact {summary['contact_share']:.0%} of {summary['samples']} samples: "
        f"{spans or 'never'}",
        f"  normal force: max {force['max']:.3g} N"
        + (f", mean in contact {mean:.3g} N" if mean is not None else ""),
        "  RMS tracking error: " + ", ".join(
            f"{k.replace('_', ' ')} {v * 1e3:.3g} mrad" for k, v in track.items()
            if v is not None),
    ]
    if summary["diverged"]:
        lines.append("  the run diverged (non-finite state) and was cut there")
    return "\n".join(lines)
