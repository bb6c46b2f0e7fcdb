"""Math namespaces so that one model source builds both CasADi SX and sympy expressions.

A model's kinetic and potential energy are written as plain Python functions of a namespace
``m`` (``m.sin``, ``m.cos``, ``m.sqrt``, ``m.pi``) and lists of scalar symbols. Handing them
:data:`CASADI` gives SX expressions for code generation; handing them :func:`sympy_namespace` gives
sympy expressions that are differentiated independently for cross-checks and LaTeX.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca


@dataclass(frozen=True)
class MathNamespace:
    """Elementary functions of one algebra."""

    name: str
    sin: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    tan: Callable[[Any], Any]
    sqrt: Callable[[Any], Any]
    exp: Callable[[Any], Any]
    log: Callable[[Any], Any]
    atan2: Callable[[Any, Any], Any]
    pi: Any


CASADI = MathNamespace(
    name="casadi", sin=ca.sin, cos=ca.cos, tan=ca.tan, sqrt=ca.sqrt, exp=ca.exp,
    log=ca.log, atan2=ca.atan2, pi=math.pi,
)

def sympy_namespace() -> MathNamespace:
    """The sympy namespace (sympy is imported on first use: a command that derives nothing
    never pays its 0.3 s import; Python keeps the module, so a second namespace costs
    nothing)."""
    import sympy as sp

    return MathNamespace(name="sympy", sin=sp.sin, cos=sp.cos, tan=sp.tan, sqrt=sp.sqrt,
                         exp=sp.exp, log=sp.log, atan2=sp.atan2, pi=sp.pi)
