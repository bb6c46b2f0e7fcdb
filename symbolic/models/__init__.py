"""Built-in robot models and the registry that resolves a model name or a user's model file."""

from itogen.symbolic.models.phantom_omni import phantom_omni
from itogen.symbolic.models.planar_arm import planar_arm
from itogen.symbolic.models.registry import (
                                      BUILTIN_MODELS,
                                      builtin_names,
                                      generate_options,
                                      load_model,
                                      load_model_file,
                                      load_workspace,
)
from itogen.symbolic.models.urdf import UrdfError, from_urdf

__all__ = [
    "BUILTIN_MODELS", "UrdfError", "builtin_names", "from_urdf", "generate_options", "load_model",
    "load_model_file", "load_workspace", "phantom_omni", "planar_arm",
]
