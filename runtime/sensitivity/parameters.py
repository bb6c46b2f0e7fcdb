"""Which of a robot's parameters matter for the mean-square error: θ's entries ranked by
dE‖ξ‖²/dθ times the ± box's half-width, with their units, and that gradient checked."""

from __future__ import annotations

import numpy as np

from itogen.runtime.core.memo import Memo
from itogen.runtime.sensitivity.analysis import gradient, predict

#: The units of a URDF's θ entries by their name's suffix (``<link>.mass``, ``<link>.com_x``,
#: ``<link>.ixx`` …, ``<joint>.damping``); the Phantom's α_i, the thesis's lumped inertia
#: parameters, have none here.
THETA_UNITS = {"mass": "kg", "com_x": "m", "com_y": "m", "com_z": "m", "ixx": "kg·m²",
               "ixy": "kg·m²", "ixz": "kg·m²", "iyy": "kg·m²", "iyz": "kg·m²",
               "izz": "kg·m²", "damping": "N·m·s/rad"}


def parameter_ranking(gen, scenario, law, theta_plant, *, top: int = 5,
                      memo: Memo | None = None) -> dict:
    """Which of the robot's parameters matter: dE‖ξ‖²/dθ_i (noise and mean parts) by the
    adjoint, with its unit, and its effect over the ± box's half-width, |g_i| hw_i (the unit
    of E‖ξ‖²), ranked; and that effect summed per link (or joint). ``memo``: as for
    :func:`~runtime.sensitivity.analysis.predict`."""
    grad = gradient(gen, scenario, law, theta_plant, whole=True, memo=memo)["theta"]
    hw = gen.theta_halfwidth
    rows = []
    for name, g, h in zip(gen.manifest["theta_names"], grad, hw, strict=True):
        body, _, kind = name.rpartition(".")
        unit = THETA_UNITS.get(kind)
        rows.append({"name": name, "body": body or name, "parameter": kind,
                     "gradient": float(g),
                     "gradient_unit": f"E‖ξ‖² per {unit}" if unit else "E‖ξ‖² per unit of θ",
                     "halfwidth": float(h), "effect_over_halfwidth": float(abs(g) * h)})
    rows.sort(key=lambda r: -r["effect_over_halfwidth"])
    bodies: dict[str, float] = {}
    for r in rows:
        bodies[r["body"]] = bodies.get(r["body"], 0.0) + r["effect_over_halfwidth"]
    return {"at": "robot θ at the perturbed case's box position, the scenario's gains",
            "grad_check_max_rel_error": whole_gradient_check(gen, scenario, law, theta_plant,
                                                             memo=memo),
            "top": rows[:top], "by_body": dict(sorted(bodies.items(), key=lambda kv: -kv[1])),
            "all": rows}


def whole_gradient_differences(gen, scenario, law, theta_plant, *, rel_step=1e-4,
                               memo: Memo | None = None) -> list:
    """Central differences of the compiled prediction's E‖ξ‖² along two random directions of
    θ: ``(direction, fd)``."""
    rng = np.random.default_rng(11)
    scale = np.maximum(np.abs(theta_plant), 1e-3)
    differences = []
    for _ in range(2):
        v = rng.standard_normal(theta_plant.size) * scale
        plus, minus = theta_plant + rel_step * v, theta_plant - rel_step * v
        differences.append((v, (predict(gen, scenario, law, plus, memo=memo)["mse"]
                                - predict(gen, scenario, law, minus, memo=memo)["mse"])
                            / (2 * rel_step)))
    return differences


def whole_gradient_check(gen, scenario, law, theta_plant, *, rel_step=1e-4,
                         memo: Memo | None = None) -> float:
    """Max relative error of dE‖ξ‖²/dθ (noise and mean parts, :func:`gradient` ``whole``)
    against :func:`whole_gradient_differences`."""
    differences = whole_gradient_differences(gen, scenario, law, theta_plant, rel_step=rel_step,
                                             memo=memo)
    ad = gradient(gen, scenario, law, theta_plant, whole=True, memo=memo)["theta"]
    return float(max(abs(float(ad @ v) - fd) / max(abs(fd), 1e-300) for v, fd in differences))
