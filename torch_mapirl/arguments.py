"""Checks of plain Python arguments (counts, sizes, caps) shared by every room of the package."""

from __future__ import annotations

import numbers

from torch_mapirl.errors import ArgumentError

__all__ = ["check_int"]


def check_int(
    value,
    name: str,
    *,
    minimum: int = 1,
    allow_none: bool = False,
    error: type[Exception] = ArgumentError,
):
    """Return ``value`` if it is an integer ``>= minimum`` (or ``None`` when allowed), else raise.

    ``bool`` is refused although it subclasses ``int`` (``steps=True`` is a mistake, not 1);
    NumPy integers are accepted and returned as Python ints.

    Args:
        value: The argument to check.
        name: Its name, as the caller spells it, for the message.
        minimum: Smallest accepted value.
        allow_none: Whether ``None`` is accepted (and returned unchanged).
        error: The exception class to raise (an :class:`ArgumentError` by default).

    Returns:
        ``value`` as a Python ``int``, or ``None``.

    Raises:
        ArgumentError: (or ``error``) ``"<name> must be an int >= <minimum>; got <value>"``.
    """
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        alternative = " or None" if allow_none else ""
        raise error(f"{name} must be an int >= {minimum}{alternative}; got {value!r}")
    return int(value)
