"""The error every user-facing failure raises: the CLI prints its message on one line, exit 2."""

from itogen.symbolic.messages import NamesParameters


class ItogenError(NamesParameters, Exception):
    """A failure caused by user input or environment, reported without a traceback.

    ``ItogenError.naming("{seeds} must be at least 1")`` names a parameter, which the CLI
    spells as its flag (:mod:`symbolic.messages`).
    """

    user_error = True


def require_positive(value: float | None, parameter: str, unit: str) -> None:
    """A given noise level (or any intensity) must be a positive finite number: refused in one
    line naming ``parameter`` (None: not given, nothing to check)."""
    if value is not None and not (value > 0 and value != float("inf")):
        raise ItogenError.naming(f"{{{parameter}}} must be a positive number [{unit}], not "
                                 f"{value:g}")
