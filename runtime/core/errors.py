"""The error every user-facing failure raises: the CLI prints its message on one line, exit 2."""


class ItogenError(Exception):
    """A failure caused by user input or environment, reported without a traceback."""

    user_error = True
