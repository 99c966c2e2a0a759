r"""The paper's evaluation metrics (docs/math.md, Metrics), always against the TRUE reward.

* [`reward_error`][] — ``‖w* − w^L‖₂``, unnormalized.
* [`value_loss`][] — ``V* − V^L = αᵀV^{π*(w*)}(w*) − αᵀV^{π*(w^L)}(w*)``: the learned reward's
  optimal policy (ties broken by lowest action index) scored on the true reward from α.
* [`policy_disagreement`][] — the fraction of states whose sets of optimal actions differ.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError
from torch_mapirl.mdp import (
    TabularMDP,
    check_reward,
    greedy_policy,
    near_best,
    policy_evaluation,
    policy_iteration,
)

__all__ = ["reward_error", "value_loss", "policy_disagreement", "optimal_policy"]


def reward_error(true_weight: Tensor, learned_weight: Tensor) -> float:
    """``‖w* − w^L‖₂``.

    Raises:
        ArgumentError: The two weights differ in shape.
    """
    true_weight, learned_weight = torch.as_tensor(true_weight), torch.as_tensor(learned_weight)
    if true_weight.shape != learned_weight.shape:
        raise ArgumentError(
            f"true_weight and learned_weight must have the same shape; got "
            f"{tuple(true_weight.shape)} and {tuple(learned_weight.shape)}"
        )
    true_weight = true_weight.detach().to(torch.float64)
    difference = true_weight - learned_weight.detach().to(device=true_weight.device, dtype=torch.float64)
    return float(torch.linalg.vector_norm(difference))


def optimal_policy(mdp: TabularMDP, reward: Tensor) -> Tensor:
    """π*(R) with ties broken by the lowest action index (docs/math.md, Metrics), ``(S,)`` int64."""
    checked = check_reward(mdp, reward)
    return greedy_policy(policy_iteration(mdp, checked.tensor.detach()).q)


def value_loss(
    mdp: TabularMDP,
    true_reward: Tensor,
    learned_reward: Tensor,
    *,
    true_value: float | None = None,
) -> float:
    """``V* − V^L``: how much true value the learned reward's optimal policy gives up.

    Args:
        mdp: The MDP (its ``initial`` is α).
        true_reward: ``(S,)`` or ``(S, A)`` true reward.
        learned_reward: ``(S,)`` or ``(S, A)`` learned reward.
        true_value: ``αᵀV*`` of the true reward if already known (saves one solve when the
            metric is logged repeatedly).

    Returns:
        A non-negative float (up to rounding).
    """
    true_reward = check_reward(mdp, true_reward, "true_reward").tensor.detach()
    if true_value is None:
        true_value = float(mdp.initial @ policy_iteration(mdp, true_reward).values)
    learned = optimal_policy(mdp, learned_reward)
    return true_value - float(mdp.initial @ policy_evaluation(mdp, true_reward, learned))


def policy_disagreement(mdp: TabularMDP, true_reward: Tensor, learned_reward: Tensor) -> float:
    """Fraction of states whose sets of optimal actions differ between the two rewards."""
    sets = []
    for name, reward in (("true_reward", true_reward), ("learned_reward", learned_reward)):
        checked = check_reward(mdp, reward, name)
        sets.append(near_best(policy_iteration(mdp, checked.tensor.detach()).q))
    return float((sets[0] != sets[1]).any(-1).to(torch.float64).mean())
