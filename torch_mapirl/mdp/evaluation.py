r"""Policy evaluation: the values of a fixed policy, and action values from state values.

``V^π = (I − γT^π)^{-1} R^π`` by one linear solve per policy and
``Q(s, a) = R(s, a) + γ Σ_{s'} P(s'|s, a) V(s')`` (the paper's Eq. 1). These are the seam other
rooms use: policy iteration, the region test of [`OptimalQ`][torch_mapirl.OptimalQ] and the metrics
all evaluate through [`evaluate_policy`][], so a cached factorization gives bit-identical
values to the solver that made it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError
from torch_mapirl.mdp.checks import CheckedReward, check_policy, check_reward
from torch_mapirl.mdp.linalg import Factorization
from torch_mapirl.mdp.systems import factorize_policy
from torch_mapirl.mdp.tabular import TabularMDP

__all__ = [
    "PolicyValues",
    "policy_reward",
    "q_values",
    "q_from_values",
    "evaluate_policy",
    "policy_evaluation",
]


@dataclass(frozen=True)
class PolicyValues:
    """The exact values of one policy under one reward.

    Attributes:
        q: ``(S, A)`` action values ``Q^π``.
        values: ``(S,)`` state values ``V^π``.
    """

    q: Tensor
    values: Tensor


def policy_reward(reward: CheckedReward, policy: Tensor) -> Tensor:
    """``R^π``: the expected reward of following ``policy`` for one step.

    Args:
        reward: A checked reward ``(..., S)`` or ``(..., S, A)``.
        policy: Int64 actions ``(..., S)`` or probabilities ``(..., S, A)``, already checked.

    Returns:
        ``(..., S)``.
    """
    if reward.state_only:
        return reward.tensor
    if policy.dtype == torch.int64:
        return reward.tensor.gather(-1, policy[..., None]).squeeze(-1)
    return (reward.tensor * policy).sum(-1)


def q_values(mdp: TabularMDP, reward: CheckedReward, values: Tensor) -> Tensor:
    """``R + γ T V`` for a checked reward and values on the MDP's device and dtype.

    Args:
        mdp: The MDP.
        reward: A checked reward.
        values: ``(..., S)`` values broadcastable against the reward's batch.

    Returns:
        ``(..., S, A)`` action values.
    """
    future = mdp.expected_next(values).mul_(mdp.discount)
    return future.add_(reward.tensor[..., None] if reward.state_only else reward.tensor)


def q_from_values(mdp: TabularMDP, reward: Tensor, values: Tensor) -> Tensor:
    r"""``Q(s, a) = R(s, a) + γ Σ_{s'} P(s'|s,a) V(s')`` (Eq. 1).

    Args:
        mdp: The MDP.
        reward: ``(..., S)`` or ``(..., S, A)``.
        values: ``(..., S)``, broadcastable against the reward's batch dims.

    Returns:
        ``(..., S, A)`` action values.

    Raises:
        ArgumentError: ``values`` does not end in ``S``.
    """
    checked = check_reward(mdp, reward)
    if values.shape[-1:] != (mdp.num_states,):
        raise ArgumentError(f"values must have shape (..., {mdp.num_states}); got {tuple(values.shape)}")
    return q_values(mdp, checked, values.to(device=mdp.device, dtype=mdp.dtype))


def evaluate_policy(
    mdp: TabularMDP, reward: CheckedReward, policy: Tensor, factorization: Factorization
) -> PolicyValues:
    """``Q^π`` and ``V^π`` of one deterministic policy with a factorization of its system.

    Args:
        mdp: The MDP.
        reward: One checked reward (no batch dims).
        policy: ``(S,)`` int64 actions.
        factorization: A factorization of ``I − γT^π`` for this policy (cached or fresh).

    Returns:
        The [`PolicyValues`][].
    """
    values = factorization.solve(policy_reward(reward, policy))
    return PolicyValues(q_values(mdp, reward, values), values)


def policy_evaluation(mdp: TabularMDP, reward: Tensor, policy: Tensor, *, backend: str = "auto") -> Tensor:
    r"""Exact values ``V^π = (I − γT^π)^{-1} R^π`` by one linear solve per policy (Eq. 1).

    Args:
        mdp: The MDP.
        reward: ``(..., S)`` or ``(..., S, A)``.
        policy: Deterministic ``(..., S)`` int actions, or stochastic ``(..., S, A)``
            probabilities; batch dims broadcast against the reward's.
        backend: Linear-solve backend ([`factorize`][torch_mapirl.mdp.linalg.factorize]).

    Returns:
        ``(..., S)`` values.
    """
    mdp.require_discounted("policy_evaluation")
    checked = check_reward(mdp, reward)
    policy, deterministic = check_policy(mdp, policy)
    policy_batch = policy.shape[:-1] if deterministic else policy.shape[:-2]
    batch = torch.broadcast_shapes(checked.batch, policy_batch)
    tail_p = policy.shape[len(policy_batch) :]
    rewards = checked.tensor.expand(*batch, *checked.tail).reshape(-1, *checked.tail)
    policies = policy.expand(*batch, *tail_p).reshape(-1, *tail_p)
    values = [
        factorize_policy(mdp, p, backend, validate=False).solve(
            policy_reward(CheckedReward(r, checked.state_only, torch.Size()), p)
        )
        for r, p in zip(rewards, policies, strict=True)
    ]
    return torch.stack(values).reshape(*batch, mdp.num_states)
