r"""Stopping criteria of [`fit_map`][torch_mapirl.fit_map]: objects called on every step's [`StepInfo`][].

A criterion returns the [`MAPStatus`][] to stop with, or ``None`` to go on. ``fit_map`` asks,
in this order, its own criteria for ``rtol``, ``max_steps`` and ``gtol``, then the user's
``stopping=`` criteria, then the one for ``timeout_sec``; the first that fires names the status::

    class AbovePosterior(StoppingCriterion):
        def __call__(self, info):
            return MAPStatus.STOPPED_BY_CRITERION if info.log_posterior > -100.0 else None

    mi.fit_map(posterior, stopping=AbovePosterior())

Any callable taking a [`StepInfo`][] works; it may also return ``True`` (read as
``MAPStatus.STOPPED_BY_CRITERION``) or ``False``. Criteria are objects, as in BoTorch's
``botorch.optim.stopping``, so that they can keep state between steps; ``reset()`` (when a
criterion has one) is called when a fit starts.
"""

from __future__ import annotations

import abc
import time
from collections.abc import Callable, Iterable

from torch_mapirl._arguments import check_tolerance
from torch_mapirl.errors import ArgumentError
from torch_mapirl.fitting._records import MAPStatus, StepInfo

__all__ = [
    "StoppingCriterion",
    "RelativeTolerance",
    "GradientTolerance",
    "MaxSteps",
    "Timeout",
    "AnyOf",
    "stopping_rules",
]


class StoppingCriterion(abc.ABC):
    """Base class of stopping criteria (subclassing it is optional: any callable works)."""

    def reset(self) -> None:
        """Forget the state of an earlier fit; called when a fit starts. The default does nothing."""
        return None

    @abc.abstractmethod
    def __call__(self, info: StepInfo) -> MAPStatus | None:
        """Decide on the point just evaluated.

        Args:
            info: The starting (or resumed) point, or the point after a step.

        Returns:
            The status to stop with, or ``None`` to go on.
        """


class RelativeTolerance(StoppingCriterion):
    """Stop when ``|f_t − f_{t−1}| ≤ rtol·max(1, |f_t|)`` for consecutive objectives ``f``.

    The first point a fit shows it (the start, or the point a resumed fit continues from) is only
    remembered.

    Args:
        rtol: The tolerance (``>= 0``).

    Raises:
        ArgumentError: ``rtol`` is not a number ``>= 0``.
    """

    def __init__(self, rtol: float) -> None:
        check_tolerance(rtol, "rtol")
        self.rtol = rtol
        self._previous: float | None = None

    def reset(self) -> None:
        """Forget the previous objective."""
        self._previous = None

    def __call__(self, info: StepInfo) -> MAPStatus | None:
        """Compare with the previous objective and remember this one.

        Args:
            info: The point just evaluated.

        Returns:
            ``MAPStatus.CONVERGED_RTOL`` or ``None``.
        """
        previous, self._previous = self._previous, info.log_posterior
        if previous is not None and abs(info.log_posterior - previous) <= self.rtol * max(1.0, abs(info.log_posterior)):
            return MAPStatus.CONVERGED_RTOL
        return None


class GradientTolerance(StoppingCriterion):
    """Stop when the projected-gradient norm is ``<= gtol``.

    Args:
        gtol: The tolerance (``>= 0``).

    Raises:
        ArgumentError: ``gtol`` is not a number ``>= 0``.
    """

    def __init__(self, gtol: float) -> None:
        check_tolerance(gtol, "gtol")
        self.gtol = gtol

    def __call__(self, info: StepInfo) -> MAPStatus | None:
        """Check the gradient norm.

        Args:
            info: The point just evaluated.

        Returns:
            ``MAPStatus.CONVERGED_GTOL`` or ``None``.
        """
        return MAPStatus.CONVERGED_GTOL if info.grad_norm <= self.gtol else None


class MaxSteps(StoppingCriterion):
    """Stop once ``max_steps`` steps have been taken.

    Args:
        max_steps: The step limit (an int ``>= 0``; checked by ``fit_map``).
    """

    def __init__(self, max_steps: int) -> None:
        self.max_steps = max_steps

    def __call__(self, info: StepInfo) -> MAPStatus | None:
        """Check the step count.

        Args:
            info: The point just evaluated.

        Returns:
            ``MAPStatus.MAX_STEPS`` or ``None``.
        """
        return MAPStatus.MAX_STEPS if info.step >= self.max_steps else None


class Timeout(StoppingCriterion):
    """Stop once ``seconds`` have passed since the fit started (this call of ``fit_map``, not across resumes).

    The clock is read after each evaluation, so a fit overruns by at most one step (and always
    evaluates its starting point). A fit stopped this way resumes from its checkpoint.

    Args:
        seconds: The time limit (``> 0``).
        clock: A function returning seconds (for tests); ``time.perf_counter`` by default.

    Raises:
        ArgumentError: ``seconds`` is not a number ``> 0``.
    """

    def __init__(self, seconds: float, *, clock: Callable[[], float] = time.perf_counter) -> None:
        check_tolerance(seconds, "timeout_sec", positive=True)
        self.seconds, self.clock = seconds, clock
        self._start = clock()

    def reset(self) -> None:
        """Start the clock."""
        self._start = self.clock()

    def __call__(self, info: StepInfo) -> MAPStatus | None:
        """Check the time.

        Args:
            info: The point just evaluated (unused).

        Returns:
            ``MAPStatus.TIMEOUT`` or ``None``.
        """
        return MAPStatus.TIMEOUT if self.clock() - self._start >= self.seconds else None


def _as_status(value, criterion) -> MAPStatus | None:
    """A criterion's answer as a status: ``None``/``False`` go on, ``True`` is STOPPED_BY_CRITERION."""
    if value is None or value is False:
        return None
    if value is True:
        return MAPStatus.STOPPED_BY_CRITERION
    try:
        return MAPStatus(value)
    except (ValueError, TypeError):
        raise ArgumentError(
            f"stopping criterion {_name(criterion)} returned {value!r}; expected a MAPStatus, a bool or None"
        ) from None


def _name(criterion) -> str:
    return getattr(criterion, "__qualname__", None) or type(criterion).__qualname__


class AnyOf(StoppingCriterion):
    """Several criteria as one: they are asked in order and the first status returned wins.

    Args:
        criteria: Callables taking a [`StepInfo`][] (nested lists are not flattened).

    Raises:
        ArgumentError: A criterion is not callable.
    """

    def __init__(self, criteria: Iterable[Callable[[StepInfo], MAPStatus | bool | None]]) -> None:
        self.criteria = list(criteria)
        for criterion in self.criteria:
            if not callable(criterion):
                raise ArgumentError(f"a stopping criterion must be callable; got {type(criterion).__name__}")

    def reset(self) -> None:
        """Reset every criterion that has a ``reset`` method."""
        for criterion in self.criteria:
            reset = getattr(criterion, "reset", None)
            if callable(reset):
                reset()

    def __call__(self, info: StepInfo) -> MAPStatus | None:
        """Ask the criteria in order.

        Args:
            info: The point just evaluated.

        Returns:
            The first status returned, or ``None``.

        Raises:
            ArgumentError: A criterion returned something other than a status, a bool or ``None``.
        """
        for criterion in self.criteria:
            status = _as_status(criterion(info), criterion)
            if status is not None:
                return status
        return None


def stopping_rules(
    *, max_steps: int, rtol: float | None, gtol: float | None, stopping=None, timeout_sec: float | None = None
) -> AnyOf:
    """The criteria of one ``fit_map`` call, in the order they are asked.

    Args:
        max_steps: Step limit.
        rtol: Relative tolerance on the objective, or ``None``.
        gtol: Tolerance on the projected-gradient norm, or ``None``.
        stopping (StoppingCriterion | Sequence[StoppingCriterion] | None): A user criterion, a list or
            tuple of them, or ``None``.
        timeout_sec: Time limit in seconds, or ``None``.

    Returns:
        An [`AnyOf`][] of ``rtol``, ``max_steps``, ``gtol``, the user's criteria, the timeout.

    Raises:
        ArgumentError: A tolerance or the timeout is not a valid number, or ``stopping`` is not a
            callable, a list or tuple of callables, or ``None``.
    """
    criteria: list = [] if rtol is None else [RelativeTolerance(rtol)]
    criteria.append(MaxSteps(max_steps))
    if gtol is not None:
        criteria.append(GradientTolerance(gtol))
    if isinstance(stopping, (list, tuple)):
        criteria.extend(stopping)
    elif stopping is not None:
        criteria.append(stopping)
    if timeout_sec is not None:
        criteria.append(Timeout(timeout_sec))
    return AnyOf(criteria)
