"""Runtime side of itogen: load generated Functions, run numerics, I/O and the CLI.

``runtime.load(name_or_dir)`` returns a model's generated Functions (compiled C when a compiler
is available). The hot paths here never import ``symbolic``.
"""

from runtime.core.loader import GeneratedModel, LoadError, load

__all__ = ["GeneratedModel", "LoadError", "load"]
