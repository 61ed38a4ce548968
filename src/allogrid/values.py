"""Type tests of values read from JSON, YAML and records (one definition for every reader).

JSON and YAML give ``True`` where a number was expected as easily as ``1``, and Python
counts a bool as an int; Python's json also reads ``NaN`` and ``Infinity``. Every check of
a count or a number in a file goes through these, so that all stages agree on what one is.
"""

from __future__ import annotations

import math


def is_integer(value) -> bool:
    """A whole number: an int that is not a bool (``25.0`` is a float, not one)."""
    return isinstance(value, int) and not isinstance(value, bool)


def is_count(value, minimum: int = 0) -> bool:
    """A whole number of at least ``minimum``."""
    return is_integer(value) and value >= minimum


def is_finite(value) -> bool:
    """An int or float that is neither a bool, NaN nor infinite."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
