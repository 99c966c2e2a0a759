r"""The log posterior as a function of one flat parameter vector θ, and the box it lives in.

Laplace approximations and gradient samplers work on ``θ ↦ log P(θ | X)`` rather than on a
module with parameters. :func:`log_posterior_function` evaluates a
:class:`~torch_mapirl.LogPosterior` at any θ: its reward model through
:func:`torch.func.functional_call` (the module's own parameters are never overwritten), its
prior and likelihood on the result, and gradients (and, through the adjoint of
:mod:`torch_mapirl.adjoint`, second derivatives) flow to θ.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError
from torch_mapirl.posterior import LogPosterior

__all__ = ["ParameterSpace", "parameter_space", "log_posterior_function"]


@dataclass(frozen=True)
class ParameterSpace:
    """The flat θ of a posterior: its size, dtype and the prior's box.

    Attributes:
        names: Names of the reward model's trainable parameters.
        shapes: Their shapes, in order.
        dimension: ``d``, the total number of entries.
        dtype: θ's dtype.
        low: ``(d,)`` lower bounds of the prior's box, or ``None`` without a box.
        high: ``(d,)`` upper bounds, or ``None``.
    """

    names: tuple[str, ...]
    shapes: tuple[torch.Size, ...]
    dimension: int
    dtype: torch.dtype
    low: Tensor | None
    high: Tensor | None

    @property
    def bounded(self) -> bool:
        """Whether the prior has a box."""
        return self.low is not None

    def unflatten(self, theta: Tensor) -> dict[str, Tensor]:
        """``{name: parameter}`` views of a flat θ ``(d,)``."""
        out, offset = {}, 0
        for name, shape in zip(self.names, self.shapes, strict=True):
            n = shape.numel()
            out[name] = theta[offset : offset + n].view(shape)
            offset += n
        return out

    def inside(self, theta: Tensor) -> Tensor:
        """Whether each row of ``theta`` ``(..., d)`` lies in the box (always true without one)."""
        if not self.bounded:
            return torch.ones(theta.shape[:-1], dtype=torch.bool, device=theta.device)
        return ((theta >= self.low) & (theta <= self.high)).all(-1)


def parameter_space(posterior: LogPosterior) -> ParameterSpace:
    """The flat parameter space of ``posterior``'s reward model.

    Args:
        posterior: The posterior.

    Returns:
        Its :class:`ParameterSpace`.

    Raises:
        ArgumentError: ``posterior`` is not a :class:`~torch_mapirl.LogPosterior`, or its reward
            model has no trainable parameters.
    """
    if not isinstance(posterior, LogPosterior):
        raise ArgumentError(f"posterior must be a LogPosterior; got {type(posterior).__name__}")
    named = [(n, p) for n, p in posterior.reward_model.named_parameters() if p.requires_grad]
    if not named:
        raise ArgumentError("the reward model has no trainable parameters")
    dimension = sum(p.numel() for _, p in named)
    dtype = named[0][1].dtype
    low = high = None
    bounds = None if posterior.prior is None else posterior.prior.bounds
    if bounds is not None:
        low, high = (b.detach().to(dtype).expand(dimension).clone() for b in bounds)
    return ParameterSpace(
        names=tuple(n for n, _ in named),
        shapes=tuple(p.shape for _, p in named),
        dimension=dimension,
        dtype=dtype,
        low=low,
        high=high,
    )


def log_posterior_function(posterior: LogPosterior, space: ParameterSpace | None = None) -> Callable[[Tensor], Tensor]:
    """``θ ↦ log P(θ | X)`` (up to a constant) for a flat θ ``(d,)``, differentiable to any order.

    The smooth log prior is used (no ``−∞`` outside the box): samplers keep θ inside through
    a bijection, and a Laplace approximation is taken at a point inside.

    Args:
        posterior: The posterior.
        space: Its :class:`ParameterSpace` (computed when omitted).

    Returns:
        A function of θ returning a 0-dim tensor.
    """
    space = space or parameter_space(posterior)
    model, prior, likelihood = posterior.reward_model, posterior.prior, posterior.likelihood

    def log_posterior(theta: Tensor) -> Tensor:
        log_likelihood = likelihood(torch.func.functional_call(model, space.unflatten(theta), ()))
        if prior is None:
            return log_likelihood
        return prior(theta, enforce_support=False) + log_likelihood

    return log_posterior
