"""Built-in robot models and the registry that resolves a model name or a user's model file."""

from symbolic.models.phantom_omni import phantom_omni
from symbolic.models.planar_arm import planar_arm
from symbolic.models.registry import BUILTIN_MODELS, builtin_names, load_model, load_model_file
from symbolic.models.urdf import UrdfError, from_urdf

__all__ = [
    "BUILTIN_MODELS", "UrdfError", "builtin_names", "from_urdf", "load_model", "load_model_file",
    "phantom_omni", "planar_arm",
]
