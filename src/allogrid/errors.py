"""The one exception type the command line turns into a clean message (no traceback)."""


class AllogridError(Exception):
    """A user-facing error: bad input, a wrong parameter, a missing or corrupt file.

    The message must name what was wrong and what was expected.
    """
