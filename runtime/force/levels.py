"""What a force JSON (what ``itogen force --json`` printed, or the force.json of ``--out``)
gives an online observer: its noise levels, time step, lag, α, friction and model-error
floor, checked against the model it is used with."""

from __future__ import annotations

import numpy as np

from itogen.runtime.force.ekf import NoiseLevels
from itogen.runtime.force.imm import Modes


def read_levels(levels) -> dict:
    """What ``itogen force --json`` printed (a path to it, its text parsed as a dict, or a
    :class:`~runtime.force.result.ForceResult`), checked for what an observer needs."""
    import json
    from pathlib import Path

    from itogen.runtime.core.errors import ItogenError

    if hasattr(levels, "as_dict"):
        levels = levels.as_dict()
    if isinstance(levels, str | Path):
        path = Path(levels)
        if not path.is_file():
            raise ItogenError.naming(f"{{levels}} is the JSON `itogen force --json` printed; "
                                     f"{path} is not a file")
        try:
            levels = json.loads(path.read_text())
        except (ValueError, UnicodeDecodeError) as exc:
            raise ItogenError.naming(f"{{levels}} {path} is not JSON ({exc})") from None
    needed = ("joints", "dt", "levels", "model_error_floor", "friction", "contact")
    missing = [key for key in needed if not isinstance(levels, dict) or key not in levels]
    if missing:
        raise ItogenError.naming("{levels} is not what `itogen force --json` prints: it has no "
                                 + ", ".join(missing))
    return levels


def noise_levels(document: dict) -> NoiseLevels:
    """The :class:`NoiseLevels` of a force JSON's ``levels``."""
    lv = document["levels"]
    f = lv["sigma_f"]
    return NoiseLevels(sigma_q=lv["sigma_q"], sigma_w=lv["sigma_w"],
                       sigma_f=tuple(f) if isinstance(f, list) else f,
                       sigma_a=lv.get("sigma_a", 0.0), v_eps=lv["v_eps"],
                       sigma_f0=(tuple(lv["sigma_f0"]) if isinstance(lv.get("sigma_f0"), list)
                                 else lv.get("sigma_f0", 1.0)), sigma_m=lv.get("sigma_m"))


def observer_settings(document: dict, joints: list[str], *, lag=None, alpha=None) -> dict:
    """The :class:`ForceObserver`'s settings from a force JSON, for a model of ``joints``:
    its levels, time step, α, the joints' dry friction where it was taken off, the σ band of
    its online estimate (its EKF's at lag 0, where the JSON's lag was another: the model-error
    ``floor`` and the σ ``scale``, None where the JSON has none; a contact link's
    ``torque_floor`` on the joint torques, None without one), the χ² test's friction
    ``dead_zone`` (None: none), and the two-mode filter's ``modes`` (None: one mode).
    ``lag``: seconds, or a duration such as ``"20ms"`` (None: the JSON's)."""
    from itogen.runtime.core.errors import ItogenError
    from itogen.runtime.force.online import lag_samples, parse_lag

    if list(document["joints"]) != list(joints):
        raise ItogenError.naming(f"{{levels}} are for the joints {', '.join(document['joints'])}"
                                 f", not this model's {', '.join(joints)}")
    dt = float(document["dt"])
    lag_s = document["contact"]["lag_s"] if lag is None else (
        parse_lag(lag) if isinstance(lag, str) else float(lag))
    if not lag_s >= 0:
        raise ItogenError.naming(f"{{lag}} is a duration ≥ 0, not {lag_s:g} s")
    samples = lag_samples(lag_s, dt)
    floors = document["model_error_floor"]
    same = samples == lag_samples(document["contact"]["lag_s"], dt)
    estimate = "online" if same or samples else "ekf"
    scale = (document.get("band_scale") or {}).get(estimate)     # an older JSON: none
    friction = document["friction"]
    modes = document["levels"].get("modes")
    if modes is not None:
        modes = Modes(**{key: float(modes[key]) for key in Modes.__dataclass_fields__})
    return {"modes": modes, "dt": dt, "levels": noise_levels(document), "lag": samples,
            "floor": floors[estimate],
            "scale": None if scale is None else np.asarray(scale, float),
            "torque_floor": (document.get("contact_link") or {}).get("torque_floor",
                                                                    {}).get(estimate),
            "dead_zone": document["contact"].get("dead_zone"),
            "alpha": document["contact"]["alpha"] if alpha is None else float(alpha),
            "coulomb": (np.asarray(friction["declared"], float) if friction.get("modelled")
                        else None)}
