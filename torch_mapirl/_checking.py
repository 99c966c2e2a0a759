"""The switch of the per-call checks, like ``torch.distributions``' ``validate_args``.

Everything a user builds (an MDP, demonstrations, a prior, a likelihood, a posterior) is
checked once, when it is built. What is checked again on every call is what a call receives:
the reward a likelihood or ``OptimalQ`` is given (NaN, ±∞, a size whose values would overflow),
and the log-likelihood it returns (an overflowed term). Those checks are cheap (a reduction
or two), on by default, and name what is wrong; [`validate_args`][] turns them off in a block,
for a user's own loop over inputs known to be good. The library's own loops already skip them
where the inputs are theirs: ``fit_map``, ``laplace`` and ``sample_posterior`` evaluate through
the posterior's evaluation (``torch_mapirl._evaluation``), which builds ``R = Φθ`` itself and checks θ only.
"""

from __future__ import annotations

import contextlib
from contextvars import ContextVar

from torch_mapirl.errors import ArgumentError

__all__ = ["validate_args", "validating"]

_DEFAULT = {"enabled": True}
_OVERRIDE: ContextVar[bool | None] = ContextVar("torch_mapirl_validate_args", default=None)


def validating() -> bool:
    """Whether the per-call checks run here (the innermost [`validate_args`][] block, else the default)."""
    value = _OVERRIDE.get()
    return _DEFAULT["enabled"] if value is None else value


class validate_args(contextlib.ContextDecorator):  # noqa: N801 (a context manager, like torch.no_grad)
    """Turn the per-call checks of rewards and log-likelihoods on or off, in a block or a function.

    Args:
        enabled: ``False`` skips them; ``True`` turns them back on inside an outer ``False``.

    Example::

        with mi.validate_args(False):  # rewards known to be finite and of a safe size
            for theta in thetas:
                values.append(posterior_at(theta))

    Raises:
        ArgumentError: ``enabled`` is not a bool.
    """

    def __init__(self, enabled: bool = False) -> None:
        self.enabled = _check_bool(enabled)
        self._tokens: list = []

    def __enter__(self) -> validate_args:
        self._tokens.append(_OVERRIDE.set(self.enabled))
        return self

    def __exit__(self, *exc) -> None:
        _OVERRIDE.reset(self._tokens.pop())

    @staticmethod
    def set_default(enabled: bool) -> None:
        """Turn the checks on or off everywhere outside a block (on when the library is imported).

        Args:
            enabled: The new default.
        """
        _DEFAULT["enabled"] = _check_bool(enabled)

    @staticmethod
    def is_enabled() -> bool:
        """Whether the checks run at this point of the program."""
        return validating()


def _check_bool(enabled) -> bool:
    if not isinstance(enabled, bool):
        raise ArgumentError(f"enabled must be True or False; got {enabled!r}")
    return enabled
