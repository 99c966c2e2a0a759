r"""The log posterior ``log P(R | X) = log P(R) + log P(X | R) + const`` as a drop-in loss (Eq. 5).

The MAP objective is in docs/math.md, Algorithm 1: the region cache.
"""

from __future__ import annotations

import inspect

import torch
from torch import Tensor, nn

from torch_mapirl.errors import ArgumentError
from torch_mapirl.likelihoods import Likelihood
from torch_mapirl.priors import Prior

__all__ = ["LogPosterior", "flat_parameters"]


def flat_parameters(module: nn.Module) -> Tensor:
    """All trainable parameters of ``module`` as one vector θ (the prior's argument)."""
    parameters = [p.reshape(-1) for p in module.parameters() if p.requires_grad]
    if not parameters:
        raise ArgumentError("the reward model has no trainable parameters")
    return parameters[0] if len(parameters) == 1 else torch.cat(parameters)


def _check_no_inputs(reward_model: nn.Module) -> None:
    """Refuse a reward model whose ``forward`` needs arguments (an ``nn.Sequential`` over features, say)."""
    try:
        signature = inspect.signature(reward_model.forward)
    except (TypeError, ValueError):  # a builtin without a signature: let its first call speak
        return
    required = [
        name
        for name, parameter in signature.parameters.items()
        if parameter.default is inspect.Parameter.empty
        and parameter.kind not in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    ]
    if required:
        raise ArgumentError(
            f"reward_model must be an nn.Module whose forward() takes no arguments and returns the reward (S,) "
            f"or (S, A); {type(reward_model).__name__}.forward needs {', '.join(map(repr, required))}. Wrap a "
            "network over features in a module that holds the features and applies it (as "
            "examples/neural_reward_loop.py does), or use LinearReward / TabularReward"
        )


class LogPosterior(nn.Module):
    r"""``log P(θ) + log P(X | R_θ)`` for a reward model ``R_θ``.

    The prior is over the reward model's parameters θ, flattened in ``parameters()`` order — the
    weight ``w`` for [`LinearReward`][torch_mapirl.LinearReward], the reward itself for
    [`TabularReward`][torch_mapirl.TabularReward], every weight of a neural reward (a Gaussian prior is
    then weight decay). A box prior is enforced by projection, not by ``−∞`` (docs/math.md, Projection):
    ``forward`` uses the smooth density everywhere, and [`in_support`][] tells whether θ
    is inside the box.

    Args:
        reward_model: Module whose ``forward()`` returns a reward ``(S,)`` or ``(S, A)``.
        prior: A [`Prior`][torch_mapirl.priors.Prior], or ``None`` for a flat prior.
        likelihood: A [`Likelihood`][torch_mapirl.likelihoods.Likelihood].

    Attributes:
        last_log_prior: The prior term of the last ``forward`` (detached).
        last_log_likelihood: The likelihood term of the last ``forward`` (detached).

    Example — the posterior as a loss in your own loop::

        reward_model = mi.LinearReward(mdp)
        posterior = mi.LogPosterior(reward_model, mi.GaussianPrior(0.0, 0.1, -1.0, 1.0),
                                    mi.BoltzmannLikelihood(mdp, demos, beta=10.0))
        optimizer = torch.optim.Adam(posterior.parameters(), lr=0.01)
        for step in range(200):
            optimizer.zero_grad()
            loss = -posterior()
            loss.backward()
            optimizer.step()
    """

    def __init__(self, reward_model: nn.Module, prior: Prior | None, likelihood: Likelihood | None = None) -> None:
        super().__init__()
        if likelihood is None and isinstance(prior, Likelihood):
            raise ArgumentError(
                "LogPosterior takes (reward_model, prior, likelihood); the likelihood was passed as the prior. "
                "For a flat prior pass None: LogPosterior(reward_model, None, likelihood)"
            )
        if not isinstance(reward_model, nn.Module):
            raise ArgumentError(f"reward_model must be an nn.Module; got {type(reward_model).__name__}")
        _check_no_inputs(reward_model)
        if prior is not None and not isinstance(prior, Prior):
            raise ArgumentError(f"prior must be a Prior or None; got {type(prior).__name__}")
        if not isinstance(likelihood, Likelihood):
            raise ArgumentError(f"likelihood must be a Likelihood; got {type(likelihood).__name__}")
        self.reward_model = reward_model
        self.prior = prior
        self.likelihood = likelihood
        self.last_log_prior: Tensor | None = None
        self.last_log_likelihood: Tensor | None = None

    def _apply(self, fn, recurse=True):
        # Refuse a dtype the MDP cannot take before any submodule moves, so that a failed
        # .half() leaves the reward model, prior and likelihood where they were.
        self.likelihood.mdp.move_target(fn)
        return super()._apply(fn, recurse)

    def theta(self) -> Tensor:
        """The prior's argument: the reward model's parameters as one vector."""
        return flat_parameters(self.reward_model)

    def log_prior(self) -> Tensor:
        """The smooth log prior of the current θ (0 for a flat prior)."""
        theta = self.theta()
        if self.prior is None:
            return theta.new_zeros(())
        return self.prior(theta, enforce_support=False)

    def in_support(self) -> bool:
        """Whether θ lies inside the prior's box."""
        return self.prior is None or bool(self.prior.contains(self.theta().detach()))

    def forward(self) -> Tensor:
        """The log posterior (up to a constant): a 0-dim tensor to maximize."""
        log_prior = self.log_prior()
        log_likelihood = self.likelihood(self.reward_model())
        if log_likelihood.dim() != 0:
            raise ArgumentError(
                f"the reward model must return one reward, not a batch; the likelihood gave shape "
                f"{tuple(log_likelihood.shape)}"
            )
        self.last_log_prior = log_prior.detach()
        self.last_log_likelihood = log_likelihood.detach()
        return log_prior + log_likelihood
