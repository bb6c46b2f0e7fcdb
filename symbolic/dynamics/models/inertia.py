"""Physical rotational inertias: the check every link passes, and MuJoCo's repair when asked.

A rotational inertia about the centre of mass is physical when its principal moments are
non-negative and each is at most the sum of the other two (the triangle inequality: a moment
is ∫ρ(r² − x_k²) dV). With ``fix_inertia`` a link that fails is repaired as MuJoCo's compiler
does with ``<compiler balanceinertia="true">`` (``mjCBody::Compile``): all three principal
moments are set to their mean, so the repaired inertia is that mean times the identity in any
axes. MuJoCo refuses a negative principal moment outright; here it is repaired by the same
mean, since a negative moment always breaks the triangle inequality and the mean keeps the
trace (2∫ρ r² dV): only a trace that is not positive is refused even with ``fix_inertia``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from itogen.symbolic.dynamics.models.robot_description import (
    Link,
    RobotDescription,
    RobotDescriptionError,
)

#: How MuJoCo's repair is named in messages and notes.
REPAIR = "MuJoCo's balanceinertia"


@dataclass(frozen=True)
class InertiaRepair:
    """One link's inertia as the file gave it and as repaired.

    Parameters
    ----------
    link : str
    inertia : 6 floats
        The file's ``ixx ixy ixz iyy iyz izz`` [kg·m²] about the centre of mass.
    principal_moments : 3 floats
        Their eigenvalues [kg·m²], ascending.
    moment : float
        Each principal moment after the repair, their mean [kg·m²].
    """

    link: str
    inertia: tuple[float, ...]
    principal_moments: tuple[float, float, float]
    moment: float

    @property
    def repaired(self) -> tuple[float, ...]:
        """``ixx ixy ixz iyy iyz izz`` [kg·m²] after the repair: the mean on the diagonal."""
        return (self.moment, 0.0, 0.0, self.moment, 0.0, self.moment)

    def record(self) -> dict:
        """The manifest's entry: the file's numbers, their principal moments, the repair's."""
        return {"inertia": list(self.inertia), "principal_moments": list(self.principal_moments),
                "repaired": list(self.repaired)}

    def note(self) -> str:
        """One line for the user: which link, from which moments to which."""
        moments = ", ".join(f"{m:.4g}" for m in self.principal_moments)
        return (f"link {self.link!r}: inertia repaired as {REPAIR} does (principal moments "
                f"{moments} kg·m² → {self.moment:.4g} each)")


def principal_moments(link: Link) -> np.ndarray:
    """The eigenvalues [kg·m²] of the link's inertia about its centre of mass, ascending."""
    return np.linalg.eigvalsh(link.inertial.matrix)


def _repair(link: Link, eig: np.ndarray, problem: str, *, fix: bool) -> InertiaRepair:
    """The repair of a non-physical inertia, or the one-line refusal naming ``{fix_inertia}``."""
    where = f"link {link.name!r}"
    if not fix:
        raise RobotDescriptionError.naming(
            f"{where}: inertia {problem} {np.array2string(eig, precision=3)}); {{fix_inertia}} "
            f"repairs it as {REPAIR} does")
    moment = float(np.sum(eig)) / 3
    if moment <= 0:
        raise RobotDescriptionError(f"{where}: inertia cannot be repaired: its principal "
                                    f"moments {np.array2string(eig, precision=3)} do not sum "
                                    "to a positive trace")
    return InertiaRepair(link=link.name, inertia=tuple(float(v) for v in link.inertial.inertia),
                         principal_moments=tuple(float(v) for v in eig), moment=moment)


def check_link(link: Link, *, fix: bool) -> InertiaRepair | None:
    """None if the link's inertia is physical; else its repair (``fix``) or a refusal.

    Raises
    ------
    RobotDescriptionError
        Not positive semi-definite, or breaking the triangle inequality, without ``fix``
        (the message names ``{fix_inertia}``); a trace that is not positive, with it.
    """
    eig = principal_moments(link)
    tol = 1e-12 * max(1.0, np.abs(eig).max())
    if eig[0] < -tol:
        return _repair(link, eig, "is not positive semi-definite (eigenvalues", fix=fix)
    if eig[2] > eig[0] + eig[1] + tol:
        return _repair(link, eig, "violates the triangle inequality (principal moments",
                       fix=fix)
    return None


def physical_inertias(robot: RobotDescription, *, fix: bool = False):
    """``(robot, repairs)``: the description with every link's inertia physical (repaired
    where ``fix`` allows), and the :class:`InertiaRepair` of each repaired link, file order.

    Raises
    ------
    RobotDescriptionError
        See :func:`check_link`.
    """
    links, repairs = [], []
    for link in robot.links:
        repair = check_link(link, fix=fix)
        if repair is not None:
            repairs.append(repair)
            link = dataclasses.replace(link, inertial=dataclasses.replace(
                link.inertial, inertia=repair.repaired))
        links.append(link)
    if not repairs:
        return robot, ()
    return dataclasses.replace(robot, links=tuple(links)), tuple(repairs)
