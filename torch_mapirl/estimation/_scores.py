"""Per-choice scores ``∂ log π(a|s)/∂θ``, all at once: the likelihood's batched Jacobian, pulled back.

The robust and OPG covariances need the score of every observed choice. Choices at the same
(state, action) pair share their score, so only the ``K`` distinct pairs are differentiated: the
likelihood gives ``∂ log π(a_k|s_k)/∂reward`` for all of them in one batch
([`choice_jacobian`][torch_mapirl.likelihoods.ChoiceLikelihood.choice_jacobian]: one vmapped
backward pass through ``OptimalQ``'s adjoint, or one multi-right-hand-side solve), and the reward
model's vector-Jacobian product, vmapped over the ``K`` rows, takes them to θ.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl._posterior import LogPosterior
from torch_mapirl.inference import ParameterSpace

__all__ = ["ChoiceScores", "choice_scores", "reward_at"]


@dataclass(frozen=True)
class ChoiceScores:
    """The scores of the observed choices, stored once per distinct (state, action) pair.

    Attributes:
        pair_scores: ``(K, d)`` score of each distinct observed pair.
        pair_of_choice: ``(N,)`` int64, the pair of every observed choice (in the demonstrations'
            row-major order of their valid steps).
        trajectory_of_choice: ``(N,)`` int64, the trajectory (panel unit piece) of every choice.
        unit_of_choice: ``(N,)`` int64, the unit of every choice (its trajectory's
            ``Demonstrations.units``: the pieces of a panel unit split at a gap share it).
    """

    pair_scores: Tensor
    pair_of_choice: Tensor
    trajectory_of_choice: Tensor
    unit_of_choice: Tensor

    def cluster_totals(self, cluster: str | None) -> Tensor:
        """``(clusters, d)`` sums of the choices' scores per ``"unit"``, ``"trajectory"``, or (``None``) choice."""
        per_choice = self.pair_scores[self.pair_of_choice]
        if cluster is None:
            return per_choice
        owner = self.unit_of_choice if cluster == "unit" else self.trajectory_of_choice
        _, owner = torch.unique(owner, return_inverse=True)  # only the clusters that hold a choice
        count = int(owner.max()) + 1 if owner.numel() else 0
        totals = per_choice.new_zeros(count, per_choice.shape[1])
        return totals.index_add_(0, owner, per_choice)


def reward_at(posterior: LogPosterior, space: ParameterSpace, theta: Tensor) -> Tensor:
    """The posterior's reward model evaluated at the flat ``theta`` (its own parameters untouched)."""
    return torch.func.functional_call(posterior.reward_model, space.unflatten(theta), ())


def choice_scores(posterior: LogPosterior, space: ParameterSpace, theta: Tensor) -> ChoiceScores:
    """The scores of ``posterior``'s observed choices at ``theta``, in one batched pass.

    Args:
        posterior: A posterior whose likelihood is a ``ChoiceLikelihood``.
        space: Its parameter space.
        theta: ``(d,)`` the point (the MLE).

    Returns:
        The [`ChoiceScores`][].
    """
    likelihood = posterior.likelihood
    demos = likelihood.demonstrations
    mask = demos.mask
    pairs = demos.states[mask] * likelihood.mdp.num_actions + demos.actions[mask]
    distinct, pair_of_choice = torch.unique(pairs, return_inverse=True)
    trajectory = torch.arange(demos.num_trajectories)[:, None].expand_as(demos.states)[mask]
    unit = demos.units.cpu()[:, None].expand_as(demos.states)[mask]
    theta = theta.detach()
    reward, pull_back = torch.func.vjp(lambda point: reward_at(posterior, space, point), theta)
    jacobian = likelihood.choice_jacobian(reward, distinct.to(reward.device))  # (K, *reward.shape)
    (scores,) = torch.func.vmap(pull_back)(jacobian.to(reward.dtype))
    return ChoiceScores(scores.detach(), pair_of_choice, trajectory, unit)
