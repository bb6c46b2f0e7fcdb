"""The report's identification section: the packaged double pendulum with viscous friction as the
arm a user really has, a CAD guess of it (masses ±20 %, centres ±1.5 cm, inertias ±30 %, no
friction) as the URDF, two closed-loop records of the true arm driven by the guess, and the arm
identified back by the three methods, each against the truth. What it finds is kept as the
capability's results."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from itogen.runtime.report.context import ReportContext

ROBOT = "double_pendulum"
#: The records' length [s]: a full run's, and a quick run's.
SECONDS, QUICK_SECONDS = 6.0, 3.0
METHODS = ("wls", "consistent", "ml")


def mass_matrix_error(model, p, truth, *, postures: int = 50) -> float:
    """‖M_p − M_truth‖ / ‖M_truth‖ over random postures (M from the regressor)."""
    from itogen.runtime.identification.model import random_states

    q, _, _ = random_states(truth.limits, postures, seed=7)
    zero = np.zeros_like(q)

    def M(m, values):
        gravity = m.torque(q, zero, zero, values)
        return np.stack([m.torque(q, zero, np.eye(m.n)[[j] * len(q)], values) - gravity
                         for j in range(m.n)], axis=-1)

    exact = M(truth, truth.prior)
    return float(np.linalg.norm(M(model, p) - exact) / np.linalg.norm(exact))


def identification_runs(seconds: float) -> dict:
    """The case and each method's result (in-process; ``ml``'s filter is the packaged URDF's
    generated code, θ an input)."""
    from itogen.runtime.identification.identify import identify
    from itogen.runtime.identification.likelihood import FilterModel
    from itogen.runtime.identification.simulate import identification_case
    from itogen.runtime.robots import robot_path

    folder = Path(tempfile.mkdtemp(prefix="itogen-identify-"))
    case = identification_case(robot_path(ROBOT), folder, seconds=seconds)
    cad, gen = case["cad"], case["gen"]
    fm = FilterModel.of(gen, cad)
    results = {}
    for method in METHODS:
        begin = time.perf_counter()
        results[method] = identify(cad, case["rec_record"], case["val_record"], method=method,
                                   filter_model=fm)
        results[method].summary["time_s"] = time.perf_counter() - begin
    return {"case": case, "results": results}


def _number(value: float, scale: float) -> str:
    """``value`` to 4 digits, 0 where it is rounding beside the column's ``scale``."""
    return "0" if abs(value) < 1e-12 * scale else f"{value:.4g}"


def _table(case, results) -> str:
    truth, cad = case["truth"], case["cad"]
    exact, guess = cad.base.base_of(truth.prior), cad.base.base_of(cad.prior)
    head = ("| base parameter | truth | URDF (guess) | "
            + " | ".join(f"{m} ± σ (z)" for m in METHODS) + " |")
    rows = [head, "|" + "---|" * (3 + len(METHODS))]
    scale = float(np.abs(exact).max())
    for k, name in enumerate(cad.base.names):
        cells = []
        for m in METHODS:
            r = results[m]
            s = r.base_sigma[k]
            cells.append(f"{r.base[k]:.4g}" + ("" if s is None else
                                                f" ± {s:.2g} ({(r.base[k] - exact[k]) / s:+.1f})"))
        rows.append(f"| `{name}` | {_number(exact[k], scale)} | {_number(guess[k], scale)} | "
                    + " | ".join(cells) + " |")
    return "\n".join(rows)


def _figures(results, out: Path, joints) -> list[Path]:
    from itogen.runtime.identification.outputs import plot

    folder = out / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "identify_ml.png"
    plot(results["ml"], path, joints)
    return [path]


def section_identification(report, ctx: ReportContext) -> None:
    """The section's text, table and figure."""
    from itogen.runtime.identification.urdf_parameters import real_bodies

    seconds = QUICK_SECONDS if ctx.quick else SECONDS
    runs = identification_runs(seconds)
    ctx.put("identification", runs)
    case, results = runs["case"], runs["results"]
    truth, cad = case["truth"], case["cad"]
    figures = _figures(results, ctx.out, cad.joints)
    lines = []
    for m in METHODS:
        r = results[m]
        z = [abs(b - e) / s for b, e, s in zip(r.base, cad.base.base_of(truth.prior),
                                               r.base_sigma, strict=True) if s is not None]
        v = r.validation
        lines.append(
            f"| {m} | {mass_matrix_error(cad, r.p, truth):.3f} | "
            f"{np.median(z):.2f} | {v['identified']['relative_overall']:.3f} | "
            f"{sum(not real for real in real_bodies(cad, r.p))} | {r.summary['time_s']:.1f} |")
    t = case["rec_record"].t
    text = (
        f"The packaged {ROBOT} with viscous friction 0.05 N·m·s/rad on each joint is the arm; "
        f"its URDF is a guess (masses ±20 %, centres ±1.5 cm, inertias ±30 %, no friction). "
        f"Two {t[-1]:g} s records at 1 kHz of the true arm tracking multisines by the guess's "
        "inverse dynamics plus a computed-torque PD on the encoders through its M(q) "
        "(ω = 20 rad/s), with white torque noise Σ_w = 0.02 I N·m·s^½ on the plant that the "
        "commanded τ does not show, and encoders with σ_q = 1e-4 rad: "
        "`itogen identify` fits on the first and validates on the second. M(q) error: "
        "‖M − M_truth‖/‖M_truth‖ over 50 random postures (the guess's: "
        f"{mass_matrix_error(cad, cad.prior, truth):.3f}). Median |z|: of the base parameters "
        "against the truth in their own σ (0.67 for an honest σ). Validation error: the "
        "relative RMS of the low-passed commanded torque less the prediction (the guess's: "
        f"{results['ml'].validation['input_urdf']['relative_overall']:.3f}; the truth's own "
        "is not 0: the torque noise is in the plant, not in τ).\n\n"
        "| method | M(q) error | median \\|z\\| | validation error | links not real | "
        "time [s] |\n|---|---|---|---|---|---|\n" + "\n".join(lines) + "\n\n"
        + _table(case, results) + "\n\n"
        + "\n".join(f"![{p.stem}](figures/{p.name})" for p in figures))
    report.add("Identifying the arm: the double pendulum from its own records", text)
