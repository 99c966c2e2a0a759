r"""The parameters, box and optimizer of a [`fit_map`][torch_mapirl.fit_map] fit.

θ is the reward model's trainable parameters; with a box prior each parameter gets its slice of
the box, and [`project`][] clamps θ into it (exact for a box).
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl._caller import warn_at_caller
from torch_mapirl._posterior import LogPosterior
from torch_mapirl.errors import ArgumentError

__all__ = ["trainable_parameters", "parameter_bounds", "project", "feasible_ascent", "make_optimizer"]


def trainable_parameters(posterior: LogPosterior) -> list[Tensor]:
    """The reward model's parameters that require a gradient, in ``parameters()`` order.

    Args:
        posterior: The posterior being fitted.

    Returns:
        The parameters θ is made of.

    Raises:
        ArgumentError: The reward model has no trainable parameter.
    """
    parameters = [p for p in posterior.reward_model.parameters() if p.requires_grad]
    if not parameters:
        raise ArgumentError(
            f"the reward model ({type(posterior.reward_model).__name__}) has no trainable parameters "
            "(none with requires_grad=True): there is nothing to fit"
        )
    return parameters


def parameter_bounds(posterior: LogPosterior, parameters: list[Tensor]) -> list[tuple[Tensor, Tensor]] | None:
    """Per-parameter ``(low, high)`` slices of the prior's box.

    Args:
        posterior: The posterior being fitted.
        parameters: Its trainable parameters.

    Returns:
        One ``(low, high)`` pair shaped like each parameter, or ``None`` without a box.

    Raises:
        ArgumentError: The box has another number of coordinates than θ.
    """
    prior = posterior.prior
    if prior is None or prior.bounds is None:
        return None
    total = sum(p.numel() for p in parameters)
    for name, bound in zip(("low", "high"), prior.bounds, strict=True):
        if bound.numel() not in (1, total):
            raise ArgumentError(
                f"the prior's box {name} has {bound.numel()} coordinates but θ has {total} "
                "(the reward model's trainable parameters, flattened in parameters() order)"
            )
    low, high = (b.to(parameters[0].dtype).expand(total).reshape(-1) for b in prior.bounds)
    out, offset = [], 0
    for p in parameters:
        n = p.numel()
        out.append((low[offset : offset + n].reshape(p.shape), high[offset : offset + n].reshape(p.shape)))
        offset += n
    return out


def warn_if_outside(parameters: list[Tensor], bounds: list[tuple[Tensor, Tensor]] | None) -> None:
    """Warn (once, naming the first coordinate) when the start lies outside the prior's box.

    The fit projects it onto the box before the first evaluation, which moves a start the user
    chose; that should not happen without a word.

    Args:
        parameters: The trainable parameters at the start.
        bounds: Their ``(low, high)`` pairs, or ``None``.
    """
    if bounds is None:
        return
    offset, count, first = 0, 0, None
    for p, (low, high) in zip(parameters, bounds, strict=True):
        flat, lo, hi = p.detach().reshape(-1), low.expand_as(p).reshape(-1), high.expand_as(p).reshape(-1)
        bad = ((flat < lo) | (flat > hi)).nonzero().reshape(-1)
        if first is None and bad.numel():
            i = int(bad[0])
            first = (offset + i, float(flat[i]), float(lo[i]), float(hi[i]))
        count, offset = count + bad.numel(), offset + flat.numel()
    if first is not None:
        index, value, lo, hi = first
        warn_at_caller(
            f"fit_map: the start lies outside the prior's box at {count} coordinate(s), first θ[{index}] = "
            f"{value:.6g} outside [{lo:.6g}, {hi:.6g}]; it is projected onto the box before the first step",
            UserWarning,
        )


@torch.no_grad()
def project(parameters: list[Tensor], bounds: list[tuple[Tensor, Tensor]] | None) -> None:
    """Clamp every parameter into its box, in place (nothing without a box).

    Args:
        parameters: The trainable parameters.
        bounds: Their ``(low, high)`` pairs, or ``None``.
    """
    if bounds is None:
        return
    for p, (low, high) in zip(parameters, bounds, strict=True):
        p.copy_(torch.maximum(low, torch.minimum(high, p)))


def feasible_ascent(theta: Tensor, ascent: Tensor, low: Tensor, high: Tensor) -> Tensor:
    """``ascent`` without the components that push out of the box ``[low, high]`` at ``theta``.

    Args:
        theta: The point.
        ascent: A direction at it (shaped like ``theta``).
        low: Lower bounds (broadcastable).
        high: Upper bounds (broadcastable).

    Returns:
        The direction with the blocked components zeroed.
    """
    blocked = ((theta <= low) & (ascent < 0)) | ((theta >= high) & (ascent > 0))
    return torch.where(blocked, torch.zeros_like(ascent), ascent)


def make_optimizer(optimizer, parameters: list[Tensor]) -> torch.optim.Optimizer:
    """Check a given optimizer, or call a factory with the parameters.

    Args:
        optimizer (torch.optim.Optimizer | Callable): A ``torch.optim.Optimizer`` over exactly
            ``parameters``, or a factory (an optimizer class, a ``functools.partial``) called with them.
        parameters: The trainable parameters.

    Returns:
        The optimizer.

    Raises:
        ArgumentError: The optimizer holds other parameters, the factory returned no optimizer,
            or ``optimizer`` is neither.
    """
    if isinstance(optimizer, torch.optim.Optimizer):
        given = {id(p) for group in optimizer.param_groups for p in group["params"]}
        if given != {id(p) for p in parameters}:
            raise ArgumentError("optimizer must hold exactly the reward model's trainable parameters")
        return optimizer
    if callable(optimizer):
        made = optimizer(parameters)
        if not isinstance(made, torch.optim.Optimizer):
            raise ArgumentError(f"optimizer factory returned {type(made).__name__}, not a torch Optimizer")
        return made
    raise ArgumentError(f"optimizer must be a torch Optimizer, a factory or None; got {type(optimizer).__name__}")
