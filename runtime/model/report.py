"""The report's sections of the model: the derived M and N in LaTeX (sympy, independent of the
generated code), and the finding that the thesis's printed m11 (eq. 4.4) does not produce its
N1, N3 (eqs. 4.6–4.7)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from itogen.runtime.core.progress import Progress

if TYPE_CHECKING:
    from itogen.runtime.report.context import ReportContext


@dataclass(frozen=True)
class ModelResults:
    """What the model's sections found, for the inventory: where the nominal model's M(q) is
    not positive definite.

    Attributes
    ----------
    m11_negative : tuple of (float, float) or None
        The interval of q3 [rad] where m11(q3) ≤ 0 (None: m11 > 0 on the whole circle).
    m11_min : float
        The smallest m11 on the circle [kg·m²].
    """

    m11_negative: tuple[float, float] | None
    m11_min: float


def section_equations(report, ctx: ReportContext) -> None:
    """Derived M and N in LaTeX (sympy, independent of the generated code)."""
    from itogen.symbolic.dynamics.models import load_model
    from itogen.symbolic.dynamics.printing import printable

    body = []
    names = ("phantom_omni", "phantom_omni_printed", "planar_arm_2")
    bar = Progress(len(names), "derive (sympy)", enabled=ctx.progress,
                   min_seconds=1.0)
    for name in names:
        bar.running(name)
        model = load_model(name)
        d = printable(model, numeric=False)
        body.append(f"**{name}** — {model.description}\n\n"
                    f"$$M(q) = {d.latex(d.M)}$$\n\n$$N(q, \\dot q) = {d.latex(d.N)}$$\n")
        bar.step()
    report.add("Derived equations (Euler–Lagrange, eq. 4.1)", "\n".join(body))


def section_m11_finding(report, ctx: ReportContext) -> None:
    """The printed m11 (4.4) against N1, N3 (4.6–4.7), and where M(q) is indefinite."""
    from itogen.runtime.core.loader import load

    gen = load("phantom_omni")
    q3 = np.linspace(-np.pi, np.pi, 20001)
    m11 = np.array(gen.M.map(q3.size)(np.vstack([np.zeros_like(q3), q3]),
                                      gen.theta_nominal))[0, 0::2]
    negative = q3[m11 <= 0]
    printed = next(c for c in ctx.checks if c.name == "phantom_printed_m11_inconsistent")
    span = (f"m11(q3) ≤ 0 for q3 ∈ [{negative.min():.3f}, {negative.max():.3f}] rad "
            f"(minimum {m11.min():.3g} kg·m²)" if negative.size else "m11 > 0 everywhere")
    ctx.put("model", ModelResults(
        m11_negative=(float(negative.min()), float(negative.max())) if negative.size else None,
        m11_min=float(m11.min())))
    heading = "Finding: the thesis's m11 (eq. 4.4) does not produce its N1, N3 (eqs. 4.6–4.7)"
    report.add(heading, f"""
The printed m11 = α1 + α2 cos 2q3 + α3 sin 2q3 + **α4 cos q3 + α5 sin q3** does not give the
printed N: the Euler–Lagrange terms of that m11 differ from (4.6–4.7) by up to
{printed.value:.3g} of their magnitude at random states. The thesis's N1, N3 are exactly the
terms of m11 with **α4 sin q3 + α5 cos q3** (check `phantom_N_equals_thesis_4.6_4.7`), so that is
the default model (`phantom_omni`); `phantom_omni_printed` keeps the printed form. The gap is

- ΔN1 = √2 (α5 − α4) q̇1 q̇3 sin(q3 + π/4)
- ΔN3 = −(√2/2) (α5 − α4) q̇1² sin(q3 + π/4)

{printed.detail}.

With Table 4.2's nominal values, {span}: the model is only valid on part of the circle, so
itogen checks M(q) on q3 ∈ [−π/2, π/2] (q1 does not enter M).
""")
