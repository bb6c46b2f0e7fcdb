"""The built-in models whose generated code is committed, and what is generated for each."""

from __future__ import annotations

from itogen.symbolic.codegen.workspace import GenerateOptions, Workspace
from itogen.symbolic.dynamics.models.catalogue import load_model

#: What is generated for a built-in model beyond the default: the Phantom is the thesis's
#: robot, so it also gets the thesis's Kalman–Bucy observer and the Chapter 5 functions.
BUILTIN_OPTIONS: dict[str, GenerateOptions] = {
    "phantom_omni": GenerateOptions(observers=("kalman-bucy",), sensitivity=True),
    "phantom_omni_printed": GenerateOptions(observers=("kalman-bucy",), sensitivity=True),
}

#: The models whose generated code is committed.
COMMITTED_MODELS = ("phantom_omni", "planar_arm_2")


def generate_options(name: str) -> GenerateOptions:
    """What is generated for a model by name (a built-in's own options, else the default)."""
    return BUILTIN_OPTIONS.get(name, GenerateOptions())


def load_workspace(name: str) -> Workspace:
    """A new workspace of a built-in model with its generate options."""
    return Workspace(load_model(name), generate_options(name))
