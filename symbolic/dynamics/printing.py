"""M(q) and N(q, q̇) for reading (``itogen derive``), from the sympy derivation.

A model written by hand prints exactly and in its parameters θ. A URDF's model prints
numerically, at its nominal θ: its θ is ten inertial parameters per link and its kinematics are
decimals, so the exact form is a sum over dozens of symbols with 60-digit fractions
(chain_prismatic's 3 joints: 180 KB of text after 100 s of simplification). At θ's values, with
coefficients rounded to :data:`DIGITS` significant digits, the same robot prints in 10 KB.
"""

from __future__ import annotations

from itogen.symbolic.dynamics.lagrangian import RobotModel, SympyDerivation
from itogen.symbolic.progress import Silent, Steps

#: Significant digits of a numeric coefficient.
DIGITS = 6
#: A numeric entry's terms below this fraction of its largest coefficient are not printed:
#: at no q do they move the entry by a printed digit of its largest term (e.g. 1.3e-11·sin q₂
#: beside 0.0067·cos q₂ in the double pendulum's m₁₁, 2e-9 of it, left by an rpy of π/2 in
#: floating point).
DROP = 1e-7


def printable(model: RobotModel, *, numeric: bool, steps: Steps | None = None
              ) -> SympyDerivation:
    """M and N simplified for printing; ``numeric``: at θ's nominal values, rounded.

    ``steps`` is told each stage: the differentiation, then each entry simplified (the exact
    form: ``simplify`` for n ≤ 2, else trigsimp of the expansion, collected in q̇; slow for
    n ≥ 3). The numeric one simplifies M's upper triangle and mirrors it (M is symmetric).
    """
    import sympy as sp

    n, steps = model.n, steps or Silent()
    upper = [("M", i, j) for i in range(n) for j in range(n) if j >= i or not numeric]
    entries = upper + [("N", i, 0) for i in range(n)]
    steps.remaining(1 + len(entries))
    steps.running("differentiating T and V (sympy)")
    d = model.sympy
    steps.step()
    values = {s: sp.Float(float(v), 17) for s, v in zip(d.theta, model.param_nominal)}
    if numeric:
        def simplify(e):
            return sp.collect(sp.trigsimp(_rounded(sp.expand(e.xreplace(values)))), d.qdot)
    elif n <= 2:
        simplify = sp.simplify
    else:
        def simplify(e):
            return sp.collect(sp.trigsimp(sp.expand(e)), d.qdot)
    M, N = sp.zeros(n, n), sp.zeros(n, 1)
    for name, i, j in entries:
        steps.running(f"simplifying {name}[{i + 1},{j + 1}]" if name == "M"
                      else f"simplifying N[{i + 1}]")
        if name == "M":
            M[i, j] = simplify(d.M[i, j])
            if numeric:
                M[j, i] = M[i, j]
        else:
            N[i] = simplify(d.N[i])
        steps.step()
    return SympyDerivation(q=d.q, qdot=d.qdot, theta=[] if numeric else d.theta, T=d.T,
                           V=d.V, M=M, N=N)


def _rounded(expr):
    """An expanded sum with each term's coefficient rounded to :data:`DIGITS` digits and the
    terms below :data:`DROP` of the largest left out."""
    import sympy as sp

    terms = [t.as_coeff_Mul() for t in sp.Add.make_args(expr)]
    largest = max((abs(float(c)) for c, _ in terms), default=0.0)
    kept = [sp.Float(float(c), DIGITS) * rest for c, rest in terms
            if abs(float(c)) >= DROP * largest and c != 0]
    return sp.Add(*kept)


#: Measured wall time of a numeric ``printable`` [s] by joints (AMD EPYC, 2 vCPU, one core
#: busy): the double pendulum 3 s; chain_prismatic 20 s and finger_edu 38 s. UR5 (6 joints)
#: differentiated in 78 s, simplified M[1,1…4] in 30 + 8 + 8 + 8 s, and was stopped after
#: 8 min, 6 of them inside M[1,5], the 5th of its 27 entries (its N's are the larger ones).
MEASURED_SECONDS = {2: 3.0, 3: 30.0}


def estimated_seconds(n: int) -> float:
    """About how long a numeric ``printable`` of n joints takes here: the measured time, or
    beyond it growing geometrically at the measured rate per joint (×10: 8 h for 6 joints,
    which UR5's 8 min for 4 of 27 entries does not contradict)."""
    known = sorted(MEASURED_SECONDS)
    if n in MEASURED_SECONDS:
        return MEASURED_SECONDS[n]
    (n0, t0), (n1, t1) = ((k, MEASURED_SECONDS[k]) for k in known[-2:])
    rate = (t1 / t0) ** (1 / (n1 - n0))
    return t1 * rate ** (n - n1)
