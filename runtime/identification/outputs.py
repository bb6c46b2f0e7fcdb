"""What ``itogen identify`` prints and writes: the summary (identify.json), its terminal text, the
identified URDF and the figure, written into DIR all or nothing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from itogen.runtime.identification.urdf_parameters import (
    friction_of,
    inertials_of,
    real_bodies,
)


def _finite(v):
    return None if v is None or not np.isfinite(v) else float(v)


def summary_of(model, result, *, urdf, data, validate) -> dict:
    """identify.json: the method, the base parameters (names, values, σ), the standard
    parameters per link, the friction per joint, the validation's torque-prediction error for
    the input URDF and the identified one, the condition number and the time."""
    from itogen.symbolic.dynamics.regressor import V_EPS

    inertials, notes = inertials_of(model, result.p)
    base = model.base
    out = {"urdf": str(urdf), "data": str(data), "validate": validate,
           "joints": model.joints, **result.summary,
           "base_parameters": {"count": base.count, "tolerance": base.tolerance,
                               "names": list(base.names),
                               "values": [float(v) for v in result.base],
                               "sigma": [_finite(s) for s in result.base_sigma],
                               "urdf_values": base.base_of(model.prior).tolist()},
           "links": {name: (None if value is None else
                            {"mass": value[0], "com": list(map(float, value[1])),
                             "inertia": np.asarray(value[2]).tolist()})
                     for name, value in inertials.items()},
           "standard_parameters": dict(zip(model.names, map(float, result.p))),
           "real_bodies": dict(zip((body[0].link.name for body in model.tree.bodies),
                                   real_bodies(model, result.p))),
           "friction": {j: {"f_v": v, "f_c": c, "f_o": o, "v_eps": V_EPS}
                        for j, (v, c, o) in friction_of(model, result.p).items()},
           "validation_error": result.validation}
    if result.payload is not None:
        pay = result.payload
        out["payload"] = {"link": pay["link"], "base_names": pay["names"],
                          "values": pay["values"], "sigma": pay["sigma"],
                          "standard": pay["pi"].tolist()}
    out["notes"] = list(out.get("notes", [])) + notes
    return out


def text_of(summary: dict) -> str:
    """The terminal text."""
    v = summary["validation_error"]
    lines = [f"{summary['method']}: {summary['base_parameters']['count']} base parameters "
             f"from {summary['samples_fit']} samples (condition number "
             f"{summary['condition_number']:.3g}), validated on {summary['validation']}",
             "torque prediction error on the validation record, RMS per joint [N·m]:",
             "  input URDF: " + ", ".join(f"{x:.3g}" for x in v["input_urdf"]["rms_Nm"])
             + f"  (relative {v['input_urdf']['relative_overall']:.3g})",
             "  identified: " + ", ".join(f"{x:.3g}" for x in v["identified"]["rms_Nm"])
             + f"  (relative {v['identified']['relative_overall']:.3g})"]
    if "noise_levels" in summary:
        lv = summary["noise_levels"]
        lines.append(f"noise levels: σ_q = {lv['sigma_q']:.3g} rad, σ_w = {lv['sigma_w']:.3g} "
                     "N·m·s^½")
    for note in summary.get("notes", []):
        lines.append(f"note: {note}")
    return "\n".join(lines)


def _comment(summary: dict) -> str:
    from itogen.symbolic.dynamics.regressor import V_EPS

    offsets = {j: f["f_o"] for j, f in summary["friction"].items()}
    return (f"identified by itogen identify --method {summary['method']} from "
            f"{Path(summary['data']).name}; a URDF cannot hold the friction offsets f_o "
            f"[N·m] ({', '.join(f'{j} {o:.6g}' for j, o in offsets.items())}) nor the dry "
            f"friction's tanh width v_eps = {V_EPS:g} rad/s: identify.json holds them"
            .replace("--", "- -"))                       # "--" may not appear in a comment


def plot(result, path: Path, joints) -> None:
    """Measured against predicted torque on the validation record, per joint, with the
    prediction's 2σ band from the parameters' σ."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = result.series
    n = len(joints)
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.8 * n + 0.8), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(s["t"], s["measured"][:, j], color="0.3", lw=1.0, label="measured (low-passed)")
        ax.plot(s["t"], s["input"][:, j], color="tab:red", lw=0.8, ls="--", label="input URDF")
        ax.plot(s["t"], s["predicted"][:, j], color="tab:blue", lw=0.9, label="identified")
        ax.fill_between(s["t"], s["predicted"][:, j] - 2 * s["band"][:, j],
                        s["predicted"][:, j] + 2 * s["band"][:, j], color="tab:blue",
                        alpha=0.25, lw=0, label="identified ± 2σ (parameters)")
        ax.set_ylabel(f"{joints[j]}\n[N·m]", fontsize=7)
    axes[0, 0].legend(fontsize=7, ncol=2, loc="upper right")
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"itogen identify ({result.method}): torque on the validation record",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def output_writers(model, result, summary: dict) -> dict:
    """``name → write(path)`` of identified.urdf, identify.json and identify.png, for
    :func:`~runtime.core.writing.write_all`."""
    from itogen.symbolic.identification.urdf_out import identified_urdf

    inertials, _ = inertials_of(model, result.p)
    friction = {j: (max(f["f_v"], 0.0), max(f["f_c"], 0.0))
                for j, f in summary["friction"].items()}
    urdf = identified_urdf(model.urdf, inertials, friction, _comment(summary))
    text = json.dumps(summary, indent=2, allow_nan=False) + "\n"
    return {"identified.urdf": lambda path: path.write_text(urdf, encoding="utf-8"),
            "identify.json": lambda path: path.write_text(text, encoding="utf-8"),
            "identify.png": lambda path: plot(result, path, model.joints)}
