"""Runtime side of itogen: load generated Functions, run numerics, I/O and the CLI.

``runtime.load(name_or_dir)`` returns a model's generated Functions (compiled C when a compiler
is available). The hot paths build nothing symbolic: from ``symbolic`` they read only
declarations — the registry of observers and laws with their ``ctrl`` keys, error messages,
a few named constants (``tests/test_layout.py`` holds the list).
"""

from itogen.runtime.core.loader import GeneratedModel, LoadError, load

__all__ = ["GeneratedModel", "LoadError", "load"]
