"""Phantom Omni with joint 2 locked (thesis §4.2, Table 4.2, eqs. 4.2–4.8).

``variant="consistent"`` (default) uses the m11 whose Euler–Lagrange terms are the thesis's own
N1, N3 (eqs. 4.6–4.7); ``variant="printed"`` uses m11 exactly as eq. (4.4) prints it, whose
N1, N3 differ from the printed ones — kept so that the inconsistency can be shown.
"""

from __future__ import annotations

from itogen.symbolic.dynamics.lagrangian import ModelError, RobotModel

#: Table 4.2: name, nominal, ± half-width.
TABLE_4_2 = (
    ("alpha1", 6.11e-3, 0.9e-3),
    ("alpha2", -2.89e-3, 0.43e-3),
    ("alpha3", -4.24e-3, 1.01e-3),
    ("alpha4", 3.01e-3, 0.52e-3),
    ("alpha5", 2.05e-3, 0.15e-3),
    ("alpha6", 1.92e-3, 0.23e-3),
    ("alpha7", 1.60e-1, 0.05e-1),
    ("alpha8", -8.32e-3, 2.78e-3),
)

#: Joint range used to check M(q). With Table 4.2's values m11 < 0 for q3 ∈ [−3.03, −2.12] rad,
#: so the model is only valid on part of the circle; ±π/2 on q3 lies well inside.
Q_LOWER = (-1.7, -1.5707963267948966)
Q_UPPER = (1.7, 1.5707963267948966)

VARIANTS = ("consistent", "printed")


def _m11(m, q3, a, variant):
    """m11(q3) [kg·m²] (eq. 4.4); the printed form swaps sin and cos on α4, α5."""
    base = a[0] + a[1] * m.cos(2 * q3) + a[2] * m.sin(2 * q3)
    if variant == "printed":
        return base + a[3] * m.cos(q3) + a[4] * m.sin(q3)  # Eq. (4.4) as printed
    # Departs from the printed (4.4): this m11 is the one whose terms are (4.6)–(4.7).
    return base + a[3] * m.sin(q3) + a[4] * m.cos(q3)


def phantom_omni(variant: str = "consistent") -> RobotModel:
    """Build the 2-joint Phantom Omni model, q = [q1, q3].

    Parameters
    ----------
    variant : {"consistent", "printed"}
        Which m11 to use (see the module docstring).
    """
    if variant not in VARIANTS:
        raise ModelError(f"phantom_omni: unknown variant {variant!r}; use one of {VARIANTS}")

    def kinetic(m, q, qdot, a):
        # Eq. (4.2)/(4.4): M = diag(m11(q3), α6), T = ½ qdotᵀ M qdot.
        return 0.5 * _m11(m, q[1], a, variant) * qdot[0] ** 2 + 0.5 * a[5] * qdot[1] ** 2

    def potential(m, q, a):
        # Eq. (4.7)'s gravity terms α7 sin q3 + α8 cos q3 are ∂V/∂q3 of this V.
        return -a[6] * m.cos(q[1]) + a[7] * m.sin(q[1])

    name = "phantom_omni" if variant == "consistent" else "phantom_omni_printed"
    return RobotModel(
        name=name,
        n=2,
        param_names=[row[0] for row in TABLE_4_2],
        param_nominal=[row[1] for row in TABLE_4_2],
        param_halfwidth=[row[2] for row in TABLE_4_2],
        kinetic=kinetic,
        potential=potential,
        q_lower=Q_LOWER,
        q_upper=Q_UPPER,
        joint_labels=("1", "3"),
        description=f"Phantom Omni, joint 2 locked, q = [q1, q3], m11 {variant} (thesis §4.2)",
    )
