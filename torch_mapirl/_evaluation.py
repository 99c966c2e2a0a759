r"""The one evaluation of a log posterior at a flat θ: closed forms where the pieces state them, autograd elsewhere.

Every consumer — ``fit_map``, ``laplace``, every sampler kernel, PolicyWalk, ``estimate`` — asks a
[`PosteriorEvaluation`][] for ``log P(θ | X)``, its gradient and, where it has one, its
curvature. The evaluation is assembled per piece of the posterior, by what the piece's own type
states (BoTorch's closure dispatch, keyed by the pieces' types, with autograd as the fallback):

* a **reward model** whose class defines ``pull_back`` (``LinearReward``, ``TabularReward``): its
  map ``reward_at`` on a detached θ and ``(∂R/∂θ)ᵀ g`` in closed form; any other module
  (a network over features, a subclass) runs its ``forward`` through `torch.func.functional_call`
  and autograd pulls the gradient back;
* a **prior** whose class defines ``log_density_gradient`` (Gaussian, Laplace, uniform): its
  ``log_density`` and that gradient (and ``log_density_curvature``); any other prior is
  differentiated through its ``forward``;
* a **likelihood** whose class defines ``value_and_gradient`` (f_B, f_E, f_J, f_V, f_G): the
  value and ``∂L/∂R`` from one solve, the cotangents of ``Q*`` going back through the adjoint of
  Theorem 3; any other likelihood (the soft-choice one, a subclass, the user's own) through
  [`Likelihood.value_and_gradient`][torch_mapirl.likelihoods.Likelihood.value_and_gradient]'s autograd default.

A subclass that does not restate a method does not inherit its closed form: its ``forward`` is
what the user asked for. A posterior that is a subclass of ``LogPosterior``, or whose modules carry
forward hooks of the user's, is evaluated whole through autograd ([`log_posterior_function`][]).
The closed Hessian exists where the likelihood states a ``curvature`` (the Boltzmann likelihood:
inside a region ``Q*`` is linear in the reward, so only the log-softmax curves), the reward model
a constant ``reward_jacobian`` and the prior a curvature; else autograd differentiates the whole
function twice.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl._checking import validating
from torch_mapirl._piece_forms import ParameterSpace, gradient_of, likelihood_form, prior_form, reward_form, states
from torch_mapirl._posterior import LogPosterior
from torch_mapirl.errors import ArgumentError, NonFiniteError
from torch_mapirl.likelihoods import LIBRARY_HOOKS

__all__ = [
    "Evaluation",
    "PosteriorEvaluation",
    "ParameterSpace",
    "parameter_space",
    "log_posterior_function",
]


def parameter_space(posterior: LogPosterior) -> ParameterSpace:
    """The flat parameter space of ``posterior``'s reward model.

    Args:
        posterior: The posterior.

    Returns:
        Its [`ParameterSpace`][].

    Raises:
        ArgumentError: ``posterior`` is not a [`LogPosterior`][torch_mapirl.LogPosterior], or its reward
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
    """``θ ↦ log P(θ | X)`` (up to a constant) for a flat θ ``(d,)``, through the modules, differentiable to any order.

    The smooth log prior is used (no ``−∞`` outside the box): samplers keep θ inside through
    a bijection, and a Laplace approximation is taken at a point inside. This is the autograd
    route of [`PosteriorEvaluation`][]; its closed forms are checked against it.

    Args:
        posterior: The posterior.
        space: Its [`ParameterSpace`][] (computed when omitted).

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


@dataclass(frozen=True)
class Evaluation:
    """``log P(θ | X)`` at one θ, its two terms and its gradient.

    Attributes:
        log_posterior: 0-dim, the smooth log prior plus the log-likelihood.
        gradient: ``(d,)`` ``∇_θ log P``, or ``None`` when only the value was asked for.
        log_likelihood: 0-dim.
        log_prior: 0-dim (0 for a flat prior).
    """

    log_posterior: Tensor
    gradient: Tensor | None
    log_likelihood: Tensor
    log_prior: Tensor


class PosteriorEvaluation:
    """``θ ↦ log P(θ | X)``, its gradient and curvature at a flat θ ``(d,)``, one piece at a time.

    Args:
        posterior: The posterior; θ is its reward model's trainable parameters, flattened.
        closed_forms: ``False`` evaluates everything through autograd, as for a user's own
            pieces (the reference the closed forms are tested against).

    Attributes:
        space: The [`ParameterSpace`][] of θ.
        generic: Whether the posterior is evaluated whole through autograd (a ``LogPosterior``
            subclass, a user's forward hook, or ``closed_forms=False``).
    """

    def __init__(self, posterior: LogPosterior, *, closed_forms: bool = True) -> None:
        self.space = parameter_space(posterior)
        self.posterior = posterior
        self.generic = not closed_forms or type(posterior) is not LogPosterior or _hooked(posterior)
        self._function = log_posterior_function(posterior, self.space)
        if not self.generic:
            self.reward = reward_form(posterior.reward_model, self.space)
            self.prior = prior_form(posterior.prior, self.space)
            self.likelihood = likelihood_form(posterior.likelihood)
        self._second_order = (
            not self.generic and self.reward.linear and self.prior.closed and states(posterior.likelihood, "curvature")
        )
        self._curvature_key: Tensor | None = None  # θ of the last curvature, kept for runs of products

    @property
    def closed_form(self) -> bool:
        """Whether every piece is evaluated in closed form (no autograd graph at all)."""
        return not self.generic and all(form.closed for form in (self.reward, self.prior, self.likelihood))

    @property
    def second_order(self) -> bool:
        """Whether [`hessian`][] and [`hessian_vector_product`][] have a closed form."""
        return self._second_order

    def __call__(self, theta: Tensor, *, gradient: bool = True) -> Evaluation:
        """Evaluate at a flat θ ``(d,)``.

        Args:
            theta: θ, finite.
            gradient: ``False``: the value alone (no adjoint solve; ``gradient`` is ``None``).

        Raises:
            NonFiniteError: θ is not finite (the one per-call check of the closed forms: the
                reward ``Φθ`` then has the MDP's shape by construction).
        """
        theta = theta.detach()
        _check_finite(theta)
        if self.generic:
            return self._autograd(theta, gradient)
        reward = self.reward.reward(theta)
        # a closed reward model's map of a finite θ has the MDP's shape and dtype: no check; a
        # module of the user's may return anything, which the likelihood checks as it would in forward
        log_likelihood, grad_reward = self.likelihood.value_and_gradient(reward, gradient, not self.reward.closed)
        log_prior, grad_prior = self.prior.value_and_gradient(theta, gradient)
        if not gradient:
            return Evaluation(log_likelihood + log_prior, None, log_likelihood, log_prior)
        grad = self.reward.pull_back(grad_reward)
        grad = grad if grad_prior is None else grad + grad_prior
        return Evaluation(log_likelihood + log_prior, grad, log_likelihood, log_prior)

    def _autograd(self, theta: Tensor, gradient: bool) -> Evaluation:
        """The whole posterior through its modules (a subclass, a user's hook): autograd's gradient."""
        posterior, space = self.posterior, self.space
        with torch.enable_grad() if gradient else torch.no_grad():
            leaf = theta.clone().requires_grad_(gradient)
            reward = torch.func.functional_call(posterior.reward_model, space.unflatten(leaf), ())
            log_likelihood = posterior.likelihood(reward)
            prior = posterior.prior
            log_prior = leaf.new_zeros(()) if prior is None else prior(leaf, enforce_support=False)
            value = log_likelihood + log_prior
            grad = gradient_of(value, leaf) if gradient else None
        return Evaluation(value.detach(), grad, log_likelihood.detach(), log_prior.detach())

    def log_likelihood(self, theta: Tensor) -> Tensor:
        """``log P(X | R_θ)`` alone, without its gradient (what a Metropolis step needs)."""
        return self(theta, gradient=False).log_likelihood

    def function(self) -> Callable[[Tensor], Tensor]:
        """``θ ↦ log P(θ | X)`` as one autograd node whose backward is the gradient computed with the value.

        Once differentiable: a second derivative is refused (take it through [`hessian`][]).
        A generic posterior gets [`log_posterior_function`][] itself, differentiable to any order.
        """
        if self.generic:
            return self._function
        return lambda theta: _OneNode.apply(theta, self)

    # ------------------------------------------------------------------ second order
    def _curvature(self, theta: Tensor):
        """The likelihood's curvature at θ, kept for the next call (products come in runs at one θ)."""
        if self._curvature_key is None or not torch.equal(self._curvature_key, theta):
            _check_finite(theta)
            reward = self.reward.reward(theta)
            self._curvature_value = self.posterior.likelihood.curvature(reward, check=False)
            self._curvature_key = theta.detach().clone()
        return self._curvature_value

    def hessian(self, theta: Tensor) -> Tensor:
        """``∇² log P(θ | X)`` ``(d, d)``, symmetric: the closed form where [`second_order`][], else autograd's."""
        theta = theta.detach()
        if not self.second_order:
            hessian = torch.autograd.functional.hessian(self._function, theta)
        else:
            hessian = self._curvature(theta).matrix(self.reward.jacobian()) + self.prior.hessian(theta)
        return (hessian + hessian.t()) / 2

    def precision_factors(self, theta: Tensor) -> tuple[Tensor, Tensor] | None:
        """``(D, F)`` with ``−∇² log P(θ | X) = diag(D) + F Fᵀ``, where the pieces state it, else ``None``.

        The prior's curvature is diagonal (``D = −`` its per-coordinate curvature) and a likelihood
        whose curvature states a ``factor`` gives ``F`` ``(d, m)``, ``m`` its reward entries (the
        Boltzmann likelihood's ``S·A``). What a Laplace approximation over many features keeps.
        """
        theta = theta.detach()
        if not self.second_order:
            return None
        curvature = self._curvature(theta)
        if not hasattr(curvature, "factor"):
            return None
        return -self.prior.curvature_diagonal(theta), curvature.factor(self.reward.jacobian())

    def hessian_vector_product(self, theta: Tensor, vector: Tensor) -> Tensor:
        """``∇² log P(θ | X) · v``: one plain and one transposed solve with θ's region where [`second_order`][].

        Inside an optimality region the Hessian is ``(∂R/∂θ)ᵀ Jᵀ (∂²L/∂Q²) J (∂R/∂θ)`` plus the prior's.
        """
        theta = theta.detach()
        if not self.second_order:
            return torch.autograd.functional.hvp(self._function, theta, vector)[1]
        product = self.reward.pull_back(self._curvature(theta).product(self.reward.reward(vector)))
        return product + self.prior.hessian_vector_product(theta, vector)


def _check_finite(theta: Tensor) -> None:
    # one reduction in the common case; the count only when it fails
    if validating() and not math.isfinite(float(theta.sum())) and not bool(torch.isfinite(theta).all()):
        raise NonFiniteError(f"theta is not finite: {int((~torch.isfinite(theta)).sum())} of its entries")


def _hooked(posterior: LogPosterior) -> bool:
    """Whether a forward hook other than the likelihoods' own would run in the modules' forward."""
    from torch.nn.modules import module as torch_module

    if torch_module._global_forward_hooks or torch_module._global_forward_pre_hooks:
        return True
    for module in posterior.modules():
        hooks = list(module._forward_hooks.values()) + list(module._forward_pre_hooks.values())
        if any(hook not in LIBRARY_HOOKS for hook in hooks):
            return True
    return False


class _OneNode(torch.autograd.Function):
    """``θ ↦ log P(θ)`` whose backward is the gradient computed with the value."""

    @staticmethod
    def forward(ctx, theta: Tensor, evaluation: PosteriorEvaluation) -> Tensor:
        result = evaluation(theta)
        ctx.save_for_backward(result.gradient)
        return result.log_posterior

    @staticmethod
    def backward(ctx, grad_output: Tensor):
        if torch.is_grad_enabled():  # create_graph=True: a second derivative was asked for
            raise RuntimeError(
                "the closed-form log posterior is differentiable once; take Hessians through "
                "PosteriorEvaluation.hessian or torch_mapirl.inference.log_posterior_function"
            )
        (grad,) = ctx.saved_tensors
        return grad_output * grad, None
