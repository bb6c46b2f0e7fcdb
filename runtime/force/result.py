"""What ``itogen force`` estimates from one record (:class:`ForceResult`), and the JSON document
it prints from it."""

from __future__ import annotations

from dataclasses import dataclass, fields


@dataclass(frozen=True)
class ForceResult:
    """The external joint torque τ_ext of one record (:func:`runtime.force.run.run_force`): the
    summary ``--json`` prints, and the series force.csv and force.png are made from.

    Attributes
    ----------
    model : str
        The generated model (its name, or its folder).
    joints : list of str
        The joints, in q's order.
    samples : int
        The record's samples.
    dt : float
        Their spacing [s].
    bag : dict or None
        What was done to a ROS 2 bag's samples (None for a CSV).
    levels : dict
        The noise levels (σ_q [rad], σ_w [N·m·s^½], σ_f [N·m·s^-½], v_ε [rad/s]), which were
        estimated, their relative CRLB std and the fit's windows [s] and evaluations.
    momentum_observer : dict
        The momentum observers' K_O [1/s] and cutoff [Hz], or the grid and the best of each
        when tuned on the truth.
    link : str or None
        The link whose force was estimated.
    model_error_floor : dict of str to list of float
        The model's error in free motion added to each estimator's σ band [N·m].
    friction : dict
        The Coulomb friction the robot declares [N·m], and whether it was taken off.
    contact : dict
        The χ² test's false-alarm probability and the contact intervals [s] it found, online
        (EKF) and offline (smoother).
    timings_s : dict of str to float
        Each stage's wall time [s].
    errors : dict or None
        Against the record's truth, where it has one: each estimator's errors, the χ²
        detector's false alarms and delays, their ratios to the momentum observer on
        differenced encoders (None, and absent from the JSON, without a truth).
    series : dict
        The arrays: ``t`` [s]; per estimator ``(τ̂_ext, σ or None)`` [N·m], n columns;
        ``truth``; with a link, its ``forces`` [N]; with a contact link, ``contact_force``,
        the online force and its σ [N]. Not in the JSON.
    contact_link : dict or None
        The link and point whose force was the unknown (``--contact-link``): then σ_f, its
        CRLB and the model-error floor are per force component [N·s^-½, N], not per joint,
        and the χ² test is on the force; ``torque_floor``, the joint torques' own floor
        added to their bands (per estimator, [N·m]). Absent from the JSON without one.
    band_scale : dict of str to list of float or None
        Each estimator's σ scale, 1 but where its covariance was wider than its error in free
        motion (:func:`runtime.force.bands.narrowing`); each band is that scale times the
        filter's σ, with the floor added (an older JSON without it: 1).
    """

    model: str
    joints: list
    samples: int
    dt: float
    bag: dict | None
    levels: dict
    momentum_observer: dict
    link: str | None
    model_error_floor: dict
    friction: dict
    contact: dict
    timings_s: dict
    errors: dict | None = None
    series: dict | None = None
    contact_link: dict | None = None
    band_scale: dict | None = None

    def as_dict(self) -> dict:
        """The JSON document ``itogen force --json`` prints: every field but ``series``, in this
        order, ``errors`` only where the record has its truth."""
        document = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "series"}
        for key in ("errors", "contact_link", "band_scale"):
            if document[key] is None:
                del document[key]
        return document
