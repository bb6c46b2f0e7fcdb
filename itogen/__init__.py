"""itogen: a CasADi model-to-code toolchain for stochastic robot control and estimation.

``import itogen`` gives the public API (docs/api.md): ``itogen.load(model_or_folder)`` returns
a generated model's Functions, compiled to C where a compiler is found. The layers install
under this one name: ``itogen.symbolic`` (the math, written once), ``itogen.generated`` (its
output for the committed models) and ``itogen.runtime`` (loading, numerics, the command line).
"""

from __future__ import annotations

from pathlib import Path

# In a source checkout the layers are the folders beside this one (setuptools maps them under
# ``itogen.`` when it installs): let ``import itogen.runtime`` find them there as well.
_here = Path(__file__).resolve().parent
if not (_here / "runtime").is_dir() and (_here.parent / "runtime" / "__init__.py").is_file():
    __path__.append(str(_here.parent))

from itogen.runtime.core.errors import ItogenError  # noqa: E402
from itogen.runtime.core.loader import GeneratedModel, LoadError, load  # noqa: E402


def force_observer(urdf, *, levels, lag=None, alpha=None, **options):
    """The force observer of an arm, fed one sample at a time (docs/force_online.md):
    ``obs.step(t, q, tau)`` returns τ_ext ``lag`` samples late, with its σ and contact, as
    ``itogen force`` writes them online. See :func:`runtime.force.streaming.force_observer`."""
    from itogen.runtime.force.streaming import force_observer as make

    return make(urdf, levels=levels, lag=lag, alpha=alpha, **options)


__all__ = ["GeneratedModel", "ItogenError", "LoadError", "force_observer", "load"]
