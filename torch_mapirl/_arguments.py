"""Checks of plain Python arguments (counts, sizes, caps) shared by every room of the package."""

from __future__ import annotations

import math
import numbers

import numpy as np
import torch

from torch_mapirl.errors import ArgumentError

__all__ = ["integer_like", "check_int", "check_tolerance", "as_tensor", "as_generator"]


_INTEGER_TENSOR_DTYPES = (
    torch.int8, torch.int16, torch.int32, torch.int64, torch.uint8, torch.uint16, torch.uint32, torch.uint64,
)  # fmt: skip


def integer_like(value) -> int | None:
    """``value`` as a Python int if it is integer-like, else ``None``: the one rule for integers.

    Python and NumPy integers and 0-dim integer tensors are integers; ``bool`` is not
    (``steps=True`` is a mistake, not 1), nor is a float, even a whole one, nor a string.
    """
    if isinstance(value, (bool, np.bool_)):
        return None
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, torch.Tensor) and value.dim() == 0 and value.dtype in _INTEGER_TENSOR_DTYPES:
        return int(value)
    return None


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
        value (object): The argument to check.
        name: Its name, as the caller spells it, for the message.
        minimum: Smallest accepted value.
        allow_none: Whether ``None`` is accepted (and returned unchanged).
        error: The exception class to raise (an [`ArgumentError`][] by default).

    Returns:
        (int | None): ``value`` as a Python ``int``, or ``None``.

    Raises:
        ArgumentError: (or ``error``) ``"<name> must be an int >= <minimum>; got <value>"``.
    """
    if value is None and allow_none:
        return None
    integer = integer_like(value)
    if integer is None or integer < minimum:
        alternative = " or None" if allow_none else ""
        raise error(f"{name} must be an int >= {minimum}{alternative}; got {value!r}")
    return integer


def check_tolerance(value, name: str, *, positive: bool = False, allow_none: bool = False) -> float | None:
    """Return ``value`` as a float if it is a real number ``>= 0`` (``> 0`` when ``positive``).

    NaN, infinities, ``bool`` and non-numbers are refused: a NaN tolerance makes every
    comparison false, so a loop would silently run to its cap.

    Args:
        value (object): The argument to check.
        name: Its name, as the caller spells it, for the message.
        positive: Whether 0 is refused too.
        allow_none: Whether ``None`` is accepted (and returned unchanged).

    Returns:
        ``value`` as a Python ``float``, or ``None``.

    Raises:
        ArgumentError: ``"<name> must be a finite number >= 0; got <value>"``.
    """
    if value is None and allow_none:
        return None
    bad = isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value)
    if bad or value < 0 or (positive and value == 0):
        alternative = " or None" if allow_none else ""
        raise ArgumentError(f"{name} must be a finite number {'>' if positive else '>='} 0{alternative}; got {value!r}")
    return float(value)


def check_positive(value, name: str) -> float:
    """Return ``value`` as a float, or raise unless it is a finite number > 0."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ArgumentError(f"{name} must be a real number; got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value) or value <= 0:
        raise ArgumentError(f"{name} must be a finite number > 0; got {value}")
    return value


def check_fraction(value, name: str) -> float:
    """Return ``value`` as a float if it is a real number strictly between 0 and 1.

    Args:
        value (object): The argument (a probability, a level, a target rate).
        name: Its name, for the message.

    Returns:
        ``value`` as a Python ``float``.

    Raises:
        ArgumentError: ``"<name> must be a number in (0, 1); got <value>"`` — for a string
            such as ``'0.95'`` too, which would otherwise fail deep inside with ``'<' not supported``.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not 0.0 < value < 1.0:
        raise ArgumentError(f"{name} must be a number in (0, 1); got {value!r}")
    return float(value)


def as_tensor(value):
    """A NumPy array or scalar as a tensor (a copy, same dtype); anything else unchanged.

    Every public entry point that takes a tensor (rewards, weights, policies, θ) passes its
    argument through this, so NumPy inputs are accepted everywhere alike; other types then
    meet the entry point's own type check and its message.

    Args:
        value (object): The argument.

    Returns:
        (object): A tensor for NumPy input, else ``value``.
    """
    if isinstance(value, (np.ndarray, np.generic)):
        return torch.from_numpy(np.array(value))
    return value


def as_generator(generator, name: str = "generator", *, error: type[Exception] = ArgumentError) -> torch.Generator:
    """A ``torch.Generator`` as given, or a fresh CPU generator seeded with an int.

    Every entry point that draws random numbers takes either, as ``Demonstrations.sample`` does.

    Args:
        generator (torch.Generator | int): The generator or an int seed (not a bool).
        name: The argument's name, for the message.
        error: The exception class to raise (a subclass of ``ValueError``/``TypeError`` from
            [`torch_mapirl.errors`][]).

    Returns:
        The generator.

    Raises:
        ArgumentError: ``generator`` is neither (or ``error``).
    """
    seed = integer_like(generator)
    if seed is not None:
        if not -(2**63) <= seed < 2**64:
            raise error(f"{name} seed must lie in [-2**63, 2**64) (torch's 64-bit seeds); got {seed}")
        return torch.Generator().manual_seed(seed)
    if not isinstance(generator, torch.Generator):
        raise error(f"{name} must be a torch.Generator or an int seed; got {type(generator).__name__}")
    return generator
