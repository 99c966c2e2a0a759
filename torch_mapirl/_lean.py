r"""The lean evaluation of a log posterior: value and gradient in one pass, one autograd node.

The generic path evaluates ``log P(θ | X)`` through the modules: the reward model's forward, the
likelihood's checks, ``OptimalQ``'s autograd Function, ``log_softmax``, the prior, and then
autograd's engine walks the graph back. For the library's own pieces, the gradient has a
closed form around the one solve that matters, so this module computes both at once:

* ``R = Φθ`` (dense or CSR features) or ``R = θ`` (a tabular reward), without a graph;
* ``Q* = Q^π(R)`` from ``OptimalQ``'s solver (the region cache as usual), on the reward without
  its offset, as the likelihood does;
* ``L = Σ n(s, a) log softmax_a(βQ*)(s, a)`` and ``∂L/∂Q = β (n − N_s π)`` with ``N_s = Σ_a n(s, a)``;
* ``∂L/∂R = Jᵀ ∂L/∂Q``: the adjoint of Theorem 3, one transposed solve with the region's factors;
* ``∂L/∂θ = Φᵀ ∂L/∂R``, and the prior's value and gradient in closed form.

[`LeanEvaluator.supports`][] says whether a posterior is made of those pieces
(``BoltzmannLikelihood`` on ``LinearReward`` or ``TabularReward``, with a Gaussian, Laplace or
uniform prior, or none). The checks of the pieces were made when they were built; per call only
θ's finiteness is checked. The node is once differentiable: Hessians go through the generic path.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from torch_mapirl._posterior import LogPosterior
from torch_mapirl._rewards import LinearReward, TabularReward
from torch_mapirl.errors import NonFiniteError
from torch_mapirl.likelihoods import BoltzmannLikelihood
from torch_mapirl.mdp import csr
from torch_mapirl.priors import GaussianPrior, LaplacePrior, UniformPrior
from torch_mapirl.qstar import adjoint_of

__all__ = ["LeanEvaluator", "lean_log_posterior"]


class LeanEvaluator:
    """Value and gradient of one posterior's ``log P(θ | X)`` at a flat θ, without autograd.

    Args:
        posterior: A posterior that [`supports`][] accepts.
    """

    def __init__(self, posterior: LogPosterior) -> None:
        self.model, self.prior, self.likelihood = posterior.reward_model, posterior.prior, posterior.likelihood
        self.solver = self.likelihood.optimal_q
        counts = self.likelihood.counts
        self.scaled_counts = self.likelihood.data_scale * counts
        self.state_totals = self.scaled_counts.sum(-1, keepdim=True)
        self.prior_constant = self._prior_constant(posterior)

    @staticmethod
    def supports(posterior: LogPosterior) -> bool:
        """Whether the posterior is made only of pieces whose gradient this module writes out."""
        model, likelihood = posterior.reward_model, posterior.likelihood
        plain_model = type(model) in (LinearReward, TabularReward)
        priors = (GaussianPrior, LaplacePrior, UniformPrior)
        plain_prior = posterior.prior is None or type(posterior.prior) in priors
        return plain_model and plain_prior and type(likelihood) is BoltzmannLikelihood

    def reward(self, theta: Tensor) -> Tensor:
        """``R(θ)``, without a graph (the kernels of the reward models' own forward)."""
        if type(self.model) is TabularReward:
            return theta.view(self.model.weight.shape)
        features = self.model.features
        theta = theta if theta.dtype == features.dtype else theta.to(features.dtype)
        return csr.multiply(features, theta) if features.layout == torch.sparse_csr else features @ theta

    def pull_back(self, grad_reward: Tensor) -> Tensor:
        """``(∂R/∂θ)ᵀ g``: ``Φᵀ g`` for a linear reward, ``g`` flattened for a tabular one."""
        model = self.model
        if type(model) is TabularReward:
            return grad_reward.reshape(-1)
        features = model.features
        if features.dim() == 3:
            return torch.einsum("sak,sa->k", features, grad_reward)
        if features.layout == torch.sparse_csr:
            return model._features_t @ grad_reward
        return features.t() @ grad_reward

    def _prior_constant(self, posterior: LogPosterior) -> Tensor | None:
        """The prior's log density less its θ-dependent part, which is a constant (``None``: no prior).

        Taken once from the prior module at θ = 0 (the normalizer of a truncation included),
        so that a call computes only ``−½‖(θ − μ)/σ‖²`` or ``−‖θ − μ‖₁/b``.
        """
        if self.prior is None:
            return None
        theta = torch.zeros_like(posterior.theta().detach())
        with torch.no_grad():
            return self.prior(theta, enforce_support=False) - self._prior_shape(theta)[0]

    def _prior_shape(self, theta: Tensor) -> tuple[Tensor, Tensor]:
        """The θ-dependent part of the log prior, and its gradient."""
        prior = self.prior
        if isinstance(prior, GaussianPrior):
            z = (theta - prior.loc) / prior.scale
            return -0.5 * (z * z).sum(), -z / prior.scale
        if isinstance(prior, LaplacePrior):
            gap = theta - prior.loc
            return -(gap.abs() / prior.scale).sum(), -torch.sign(
                gap
            ) / prior.scale  # subgradient 0 at 0, as torch's abs
        return theta.new_zeros(()), torch.zeros_like(theta)

    def prior_value_and_grad(self, theta: Tensor) -> tuple[Tensor, Tensor]:
        """The smooth log prior (the generic path's ``enforce_support=False``) and its gradient."""
        if self.prior is None:
            return theta.new_zeros(()), torch.zeros_like(theta)
        value, grad = self._prior_shape(theta)
        return value + self.prior_constant, grad

    def __call__(self, theta: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(log P, ∇ log P, log-likelihood, log prior)`` at a flat θ.

        Raises:
            NonFiniteError: θ is not finite (the one per-call check).
        """
        if not math.isfinite(float(theta.sum())) and not bool(torch.isfinite(theta).all()):
            raise NonFiniteError(f"theta is not finite: {int((~torch.isfinite(theta)).sum())} of its entries")
        solver, beta = self.solver, self.likelihood.beta
        # θ is finite and R = Φθ has the MDP's shape by construction: no per-call check. The
        # solver centres the reward itself, and the log-softmax is shift-invariant per state.
        reward = self.reward(theta)
        solution = solver._solve_all(reward, trusted=True)
        log_policy = torch.log_softmax(beta * solution.q, dim=-1)
        log_likelihood = (self.scaled_counts * log_policy).sum()
        grad_q = beta * (self.scaled_counts - self.state_totals * log_policy.exp())
        grad_reward = adjoint_of(solver, solution, reward.dtype, grad_q)
        log_prior, grad_prior = self.prior_value_and_grad(theta)
        return log_likelihood + log_prior, self.pull_back(grad_reward) + grad_prior, log_likelihood, log_prior


class _OneNode(torch.autograd.Function):
    """``θ ↦ log P(θ)`` whose backward is the gradient computed with the value."""

    @staticmethod
    def forward(ctx, theta: Tensor, evaluator: LeanEvaluator) -> Tensor:
        value, grad, _, _ = evaluator(theta.detach())
        ctx.save_for_backward(grad)
        return value

    @staticmethod
    def backward(ctx, grad_output: Tensor):
        if torch.is_grad_enabled():  # create_graph=True: a second derivative was asked for
            raise RuntimeError(
                "the lean log posterior is differentiable once; take Hessians through "
                "torch_mapirl.inference.log_posterior_function (the generic path)"
            )
        (grad,) = ctx.saved_tensors
        return grad_output * grad, None


def lean_log_posterior(posterior: LogPosterior):
    """``θ ↦ log P(θ | X)`` as one autograd node, or ``None`` when the posterior has other pieces.

    Args:
        posterior: The posterior.

    Returns:
        A function of a flat θ ``(d,)`` returning a 0-dim tensor whose gradient is exact (to
        rounding, against the generic path), or ``None``.
    """
    if not LeanEvaluator.supports(posterior):
        return None
    evaluator = LeanEvaluator(posterior)
    return lambda theta: _OneNode.apply(theta, evaluator)
