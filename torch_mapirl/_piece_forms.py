"""The θ space of a posterior and the forms its pieces are evaluated in: closed where the piece's class states it.

A piece's closed form applies to it when its own class defines the method (``pull_back``,
``log_density_gradient``, ``value_and_gradient``): a subclass that does not restate it is
differentiated through its ``forward`` by autograd, as a user's own piece is.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl.likelihoods import Likelihood

__all__ = ["ParameterSpace", "states", "reward_form", "prior_form", "likelihood_form", "gradient_of"]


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


def states(piece: object, method: str) -> bool:
    """Whether the piece's own class (not a parent) defines ``method``: its closed form applies to it."""
    return method in type(piece).__dict__


class _ClosedReward:
    """A reward model that states its map and pull-back (``reward_at``, ``pull_back``)."""

    closed = True

    def __init__(self, model, space: ParameterSpace) -> None:
        self.model, self.shape = model, space.shapes[0]
        #: a constant Jacobian: the map is linear, so it is its own tangent
        self.linear = states(model, "reward_jacobian")

    def reward(self, theta: Tensor) -> Tensor:
        return self.model.reward_at(theta.detach().view(self.shape))  # detached: no graph is built

    def pull_back(self, grad_reward: Tensor) -> Tensor:
        return self.model.pull_back(grad_reward).reshape(-1)

    def jacobian(self) -> Tensor:
        return self.model.reward_jacobian()  # (d, *reward shape), d in θ's flat order


class _AutogradReward:
    """Any other reward module: its ``forward`` through ``functional_call``, pulled back by autograd."""

    closed = linear = False

    def __init__(self, model, space: ParameterSpace) -> None:
        self.model, self.space = model, space
        self._graph: tuple[Tensor, Tensor] | None = None  # (θ leaf, R) of the last reward

    def reward(self, theta: Tensor) -> Tensor:
        with torch.enable_grad():
            leaf = theta.detach().clone().requires_grad_(True)
            reward = torch.func.functional_call(self.model, self.space.unflatten(leaf), ())
        self._graph = (leaf, reward)
        return reward.detach()

    def pull_back(self, grad_reward: Tensor) -> Tensor:
        leaf, reward = self._graph
        return gradient_of(reward, leaf, grad_reward, retain_graph=True)


def reward_form(model, space: ParameterSpace):
    if states(model, "pull_back") and len(space.names) == 1:
        return _ClosedReward(model, space)
    return _AutogradReward(model, space)


class _FlatPrior:
    """No prior: zero, with zero gradient and curvature."""

    closed = True

    def value_and_gradient(self, theta: Tensor, gradient: bool) -> tuple[Tensor, Tensor | None]:
        return theta.new_zeros(()), None

    def hessian(self, theta: Tensor) -> Tensor:
        return theta.new_zeros(theta.numel(), theta.numel())

    def curvature_diagonal(self, theta: Tensor) -> Tensor:
        return torch.zeros_like(theta)

    def hessian_vector_product(self, theta: Tensor, vector: Tensor) -> Tensor:
        return torch.zeros_like(vector)


class _ClosedPrior:
    """A prior that states its log density's θ-dependent part, gradient and curvature per coordinate."""

    closed = True

    def __init__(self, prior, space: ParameterSpace) -> None:
        self.prior = prior
        # the smooth log prior less its kernel's sum is a constant (normalizers, the box's included)
        zero = torch.zeros(space.dimension, dtype=space.dtype)
        with torch.no_grad():
            self.constant = prior(zero, enforce_support=False) - prior.log_kernel(zero).sum()

    def value_and_gradient(self, theta: Tensor, gradient: bool) -> tuple[Tensor, Tensor | None]:
        value = self.prior.log_kernel(theta).sum() + self.constant
        return value, self.prior.log_density_gradient(theta) if gradient else None

    def hessian(self, theta: Tensor) -> Tensor:
        return torch.diag(self.prior.log_density_curvature(theta))

    def curvature_diagonal(self, theta: Tensor) -> Tensor:
        return self.prior.log_density_curvature(theta)

    def hessian_vector_product(self, theta: Tensor, vector: Tensor) -> Tensor:
        return self.prior.log_density_curvature(theta) * vector


class _AutogradPrior:
    """Any other prior: its smooth ``forward``, differentiated by autograd."""

    closed = False

    def __init__(self, prior) -> None:
        self.prior = prior

    def value_and_gradient(self, theta: Tensor, gradient: bool) -> tuple[Tensor, Tensor | None]:
        if not gradient:
            with torch.no_grad():
                return self.prior(theta, enforce_support=False), None
        with torch.enable_grad():
            leaf = theta.detach().clone().requires_grad_(True)
            value = self.prior(leaf, enforce_support=False)
        return value.detach(), gradient_of(value, leaf)


def prior_form(prior, space: ParameterSpace):
    if prior is None:
        return _FlatPrior()
    if states(prior, "log_density_gradient") and states(prior, "log_kernel"):
        return _ClosedPrior(prior, space)
    return _AutogradPrior(prior)


class _LikelihoodForm:
    """A likelihood through its own ``value_and_gradient`` (``closed``) or the base class's autograd one."""

    def __init__(self, likelihood: Likelihood, closed: bool) -> None:
        self.likelihood, self.closed = likelihood, closed
        self._method = type(likelihood).value_and_gradient if closed else Likelihood.value_and_gradient

    def value_and_gradient(self, reward: Tensor, gradient: bool, check: bool) -> tuple[Tensor, Tensor | None]:
        return self._method(self.likelihood, reward, gradient=gradient, check=check)


def likelihood_form(likelihood: Likelihood) -> _LikelihoodForm:
    return _LikelihoodForm(likelihood, states(likelihood, "value_and_gradient"))


def gradient_of(output: Tensor, leaf: Tensor, cotangent: Tensor | None = None, *, retain_graph: bool = False) -> Tensor:
    """``(∂output/∂leaf)ᵀ cotangent`` by autograd; zeros where ``output`` does not depend on ``leaf``."""
    if not output.requires_grad:  # a constant (a uniform density, a reward that ignores θ)
        return torch.zeros_like(leaf)
    (grad,) = torch.autograd.grad(output, leaf, cotangent, retain_graph=retain_graph, allow_unused=True)
    return torch.zeros_like(leaf) if grad is None else grad
