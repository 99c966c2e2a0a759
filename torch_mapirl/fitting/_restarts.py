r"""Restarts of [`fit_map`][torch_mapirl.fit_map] from starting points drawn from the prior.

Some likelihoods are not concave in θ (policy matching's ``f_J``, MaxEnt under some
horizons), and a single L-BFGS run can end in a poor local optimum. ``fit_map(...,
restarts=k, generator=g)`` fits from the current θ and from ``k − 1`` points drawn from the
prior with ``g`` (in its box), and keeps the fit with the highest log posterior; every fit is
recorded in ``MAPResult.restarts``. The draws come from ``g`` alone, so the same generator
state gives the same starts and the same answer.
"""

from __future__ import annotations

import dataclasses
import time

import torch
from torch import Tensor

from torch_mapirl._arguments import as_generator, check_int
from torch_mapirl._posterior import LogPosterior, flat_parameters
from torch_mapirl.errors import ArgumentError
from torch_mapirl.fitting._callbacks import ReadOnlyCallbacks
from torch_mapirl.fitting._optimizers import trainable_parameters
from torch_mapirl.fitting._records import MAPResult, StepInfo

__all__ = ["check_restarts", "starting_points", "set_theta", "fit_restarts"]


def check_restarts(restarts, generator, posterior: LogPosterior, checkpoint) -> int:
    """Validate the ``restarts`` and ``generator`` arguments of ``fit_map``.

    Args:
        restarts: The number of fits, ≥ 1.
        generator: The ``torch.Generator`` (or int seed) the starts are drawn with (needed for ``restarts > 1``).
        posterior: The posterior (its prior draws the starts).
        checkpoint: ``fit_map``'s checkpoint argument.

    Returns:
        ``restarts`` as an int.

    Raises:
        ArgumentError: ``restarts`` is not an int ≥ 1; with ``restarts > 1``, no generator, no
            prior to draw from, or a checkpoint (one file cannot hold several fits).
    """
    restarts = check_int(restarts, "restarts")
    if restarts == 1:
        return restarts
    if generator is None:
        raise ArgumentError(
            f"restarts={restarts} draws starting points: pass generator=torch.Generator().manual_seed(...) "
            "or an int seed; got None"
        )
    as_generator(generator)  # a generator or an int seed, else a clear error
    if posterior.prior is None:
        raise ArgumentError("restarts > 1 draw starting points from the prior, but posterior.prior is None")
    if checkpoint is not None:
        raise ArgumentError("restarts > 1 cannot share one checkpoint file; checkpoint each fit_map call yourself")
    return restarts


def starting_points(posterior: LogPosterior, dimension: int, count: int, generator: torch.Generator) -> list[Tensor]:
    """``count`` flat θ drawn from the prior (truncated to its box).

    Args:
        posterior: The posterior.
        dimension: The number of coordinates of θ.
        count: How many starts.
        generator: The source of randomness.

    Returns:
        ``count`` tensors of shape ``(dimension,)``.
    """
    return [posterior.prior.sample((dimension,), generator) for _ in range(count)]


@torch.no_grad()
def set_theta(parameters: list[Tensor], theta: Tensor) -> None:
    """Write a flat θ into the trainable parameters, in order.

    Args:
        parameters: The trainable parameters.
        theta: ``(Σ numel,)`` values.
    """
    offset = 0
    for p in parameters:
        n = p.numel()
        p.copy_(theta[offset : offset + n].reshape(p.shape).to(p.dtype))
        offset += n


def fit_restarts(
    fit, posterior: LogPosterior, optimizer, callback, restarts: int, generator, options: dict
) -> MAPResult:
    """``restarts`` fits from the current θ and the prior's draws; the best, with all recorded.

    Args:
        fit: One fit from the current θ (``fit_map``'s single-fit loop; passed in, as this module sits below it).
        posterior: The posterior.
        optimizer: An optimizer factory or ``None`` (each fit gets a fresh optimizer).
        callback: ``fit_map``'s callback argument: every fit's steps, ``on_end`` once with the best.
        restarts: The number of fits.
        generator: The source of the starting points.
        options: The other ``fit_map`` keywords. ``timeout_sec`` limits the whole call: each
            fit gets what is left of it, and starts not reached in time are not fitted (their
            fits are missing from ``restarts``).

    Returns:
        The best fit — the highest certified one, or the highest when none is certified — with
        every fit in its ``restarts``; θ is left at its weight.
    """
    parameters, generator = trainable_parameters(posterior), as_generator(generator)
    first = flat_parameters(posterior.reward_model).detach().clone()
    starts = [first, *starting_points(posterior, first.numel(), restarts - 1, generator)]
    callbacks = ReadOnlyCallbacks.from_argument(callback, lambda: True)
    during = None if callbacks is None else [_StepsOnly(c) for c in callbacks.callbacks]
    results, timeout, started = [], options.get("timeout_sec"), time.perf_counter()
    for theta in starts:
        if timeout is not None:  # the time limit is the call's, not each restart's
            left = timeout - (time.perf_counter() - started)
            if left <= 0 and results:
                break  # the starts not yet fitted are not run
            options = {**options, "timeout_sec": max(left, 1e-9)}
        set_theta(parameters, theta)
        results.append(fit(posterior, optimizer, callback=during, **options))
    # a certified fit beats an uncertified one (say, stopped by max_steps) whatever its value
    best = max(results, key=lambda result: (result.certified, result.log_posterior))
    set_theta(parameters, best.weight)
    chosen = dataclasses.replace(best, restarts=results)
    if callbacks is not None:
        callbacks.on_end(chosen)
    return chosen


class _StepsOnly:
    """A callback seen through during one restart: its steps, not its ``on_end``."""

    def __init__(self, callback) -> None:
        self.callback = callback

    def __call__(self, info: StepInfo):
        return self.callback(info)
