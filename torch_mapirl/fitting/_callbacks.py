r"""The callbacks of a [`fit_map`][torch_mapirl.fit_map] fit, each run read-only.

A callback is called with the [`StepInfo`][] of the starting point and of the point after
every step; returning ``True`` stops the fit. It runs under ``torch.no_grad()``, and θ is
checked unchanged after it: a callback that changed the reward model's parameters would
silently fork the fit from what the optimizer and its checkpoints know, so it is an error.
``StepInfo.theta`` is a copy a callback may keep or change.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from torch_mapirl.errors import ArgumentError
from torch_mapirl.fitting._records import MAPResult, StepInfo

__all__ = ["ReadOnlyCallbacks"]


def _name(callback) -> str:
    return getattr(callback, "__qualname__", None) or type(callback).__qualname__


class ReadOnlyCallbacks:
    """Several callbacks as one: all are called in order; any of them may stop the fit.

    Args:
        callbacks (Sequence[Callable]): Callables taking a [`StepInfo`][]; an object with an ``on_end(result)``
            method also gets the [`MAPResult`][].
        unchanged: Returns whether θ still holds the values the last [`StepInfo`][] was
            computed at.

    Raises:
        ArgumentError: A callback is not callable.
    """

    def __init__(self, callbacks, unchanged: Callable[[], bool]) -> None:
        self.callbacks = list(callbacks)
        self.unchanged = unchanged
        for callback in self.callbacks:
            if isinstance(callback, type):
                raise ArgumentError(
                    f"a callback must be an instance, not the class {callback.__name__}: pass {callback.__name__}(...)"
                )
            if not callable(callback):
                raise ArgumentError(f"a callback must be callable; got {type(callback).__name__}")

    @classmethod
    def from_argument(cls, callback, unchanged: Callable[[], bool]) -> ReadOnlyCallbacks | None:
        """The ``callback`` argument of ``fit_map`` (one, a list or tuple, or ``None``) as one object.

        Args:
            callback (Callable | Sequence[Callable] | None): The argument.
            unchanged: See the class.

        Returns:
            The callbacks, or ``None`` without any.

        Raises:
            ArgumentError: A callback is not callable.
        """
        if callback is None:
            return None
        return cls(callback if isinstance(callback, (list, tuple)) else [callback], unchanged)

    def __call__(self, info: StepInfo) -> bool:
        """Call every callback.

        Args:
            info: The point just evaluated.

        Returns:
            Whether any callback asked to stop.

        Raises:
            ArgumentError: A callback changed θ.
        """
        return any([self._call(callback, info) for callback in self.callbacks])

    def _call(self, callback, info: StepInfo) -> bool:
        with torch.no_grad():
            stop = bool(callback(info))
        if not self.unchanged():
            raise ArgumentError(
                f"callback {_name(callback)} changed θ at step {info.step}; callbacks must not modify the reward "
                "model's parameters (StepInfo.theta is a copy they may use)"
            )
        return stop

    def on_end(self, result: MAPResult) -> None:
        """Pass the result to every callback that has an ``on_end`` method.

        Args:
            result: The fit's outcome.
        """
        for callback in self.callbacks:
            on_end = getattr(callback, "on_end", None)
            if callable(on_end):
                on_end(result)
