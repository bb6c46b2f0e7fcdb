"""Robot models: the built-in ones by name (:mod:`.catalogue`), the Phantom Omni and planar arms
written as energies, and any fixed-base arm from its URDF (:func:`from_urdf`)."""

from itogen.symbolic.dynamics.models.catalogue import (
    BUILTIN_MODELS,
    builtin_names,
    load_model,
    load_model_file,
)
from itogen.symbolic.dynamics.models.phantom_omni import phantom_omni
from itogen.symbolic.dynamics.models.planar_arm import planar_arm
from itogen.symbolic.dynamics.models.urdf import UrdfError, from_urdf

__all__ = [
    "BUILTIN_MODELS", "UrdfError", "builtin_names", "from_urdf", "load_model", "load_model_file",
    "phantom_omni", "planar_arm",
]
