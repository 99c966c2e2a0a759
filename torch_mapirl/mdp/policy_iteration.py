r"""Howard's policy iteration with exact evaluation and warm starts.

The recommended solver at γ = 0.99: each step evaluates the policy exactly with one
factorization of ``I − γT^π`` ([`torch_mapirl.mdp.linalg`][]) and improves it greedily with
the deterministic tie-breaking of [`torch_mapirl.mdp.greedy`][], so it cannot cycle. The
factorization of the final policy is returned: it is what the region cache of
[`OptimalQ`][torch_mapirl.OptimalQ] stores and what the adjoint gradient solves with.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl.arguments import check_int
from torch_mapirl.errors import ArgumentError, ConvergenceWarning
from torch_mapirl.mdp.centering import CenteredReward, center_reward
from torch_mapirl.mdp.checks import CheckedReward, check_policy, check_reward
from torch_mapirl.mdp.evaluation import evaluate_policy
from torch_mapirl.mdp.greedy import greedy_policy
from torch_mapirl.mdp.linalg import Factorization
from torch_mapirl.mdp.results import SolveResult
from torch_mapirl.mdp.systems import factorize_policy
from torch_mapirl.mdp.tabular import TabularMDP

__all__ = ["policy_iteration"]


@dataclass(frozen=True)
class _Run:
    """Policy iteration on one reward."""

    q: Tensor
    values: Tensor
    policy: Tensor
    factorization: Factorization
    iterations: int
    converged: bool


def policy_iteration(
    mdp: TabularMDP,
    reward: Tensor,
    *,
    initial_policy: Tensor | None = None,
    max_iterations: int = 1000,
    backend: str = "auto",
) -> SolveResult:
    r"""Howard's policy iteration with exact evaluation and warm starts.

    Args:
        mdp: The MDP.
        reward: ``(..., S)`` or ``(..., S, A)``.
        initial_policy: ``(..., S)`` warm start (e.g. the policy of a nearby reward); action 0
            everywhere when omitted, as in the authors' code.
        max_iterations: Cap on improvement steps per batch element (warns with
            [`ConvergenceWarning`][torch_mapirl.errors.ConvergenceWarning] when reached).
        backend: Linear-solve backend ([`factorize`][torch_mapirl.mdp.linalg.factorize]).

    Returns:
        A [`SolveResult`][] with the factorization of the final policy's system.

    Raises:
        ArgumentError: ``initial_policy`` is stochastic or out of range, or ``max_iterations``
            is not a positive integer.
    """
    mdp.require_discounted("policy_iteration")
    checked = check_reward(mdp, reward)
    max_iterations = check_int(max_iterations, "max_iterations")
    S = mdp.num_states
    singles = checked.unbatched()
    starts = _starting_policies(mdp, initial_policy, checked.batch, len(singles))
    runs = [_run(mdp, r, p, backend, max_iterations) for r, p in zip(singles, starts, strict=True)]
    if not all(run.converged for run in runs):
        warnings.warn(
            f"policy_iteration stopped at max_iterations={max_iterations} with the policy still changing",
            ConvergenceWarning,
            stacklevel=2,
        )
    batch = checked.batch
    return SolveResult(
        q=torch.stack([run.q for run in runs]).reshape(*batch, S, mdp.num_actions),
        values=torch.stack([run.values for run in runs]).reshape(*batch, S),
        policy=torch.stack([run.policy for run in runs]).reshape(*batch, S),
        iterations=max(run.iterations for run in runs),
        converged=all(run.converged for run in runs),
        factorizations=tuple(run.factorization for run in runs),
    )


def _starting_policies(mdp: TabularMDP, initial_policy, batch: torch.Size, count: int) -> Tensor:
    """``(count, S)`` starting policies: the warm start broadcast over the batch, or zeros."""
    S = mdp.num_states
    if initial_policy is None:
        return torch.zeros(count, S, dtype=torch.int64, device=mdp.device)
    initial_policy, deterministic = check_policy(mdp, initial_policy, "initial_policy")
    if not deterministic:
        raise ArgumentError("initial_policy must be deterministic (integer actions)")
    return initial_policy.expand(*batch, S).reshape(-1, S)


def _run(mdp: TabularMDP, reward: CheckedReward, policy: Tensor, backend: str, max_iterations: int) -> _Run:
    # solved without the reward's offset so that its size moves no tie (mdp.centering)
    centered = center_reward(reward, mdp.discount)
    for iteration in range(1, max_iterations + 1):
        factorization = factorize_policy(mdp, policy, backend, validate=False)
        evaluated = evaluate_policy(mdp, centered.reward, policy, factorization)
        improved = greedy_policy(evaluated.q, current=policy)
        if torch.equal(improved, policy):
            return _restored(centered, evaluated, policy, factorization, iteration, True)
        policy = improved
    return _restored(centered, evaluated, policy, factorization, max_iterations, False)


def _restored(centered: CenteredReward, evaluated, policy, factorization, iterations: int, converged: bool) -> _Run:
    """The run's result with the reward's offset put back into the values."""
    q, values = centered.restore_values(evaluated.q), centered.restore_values(evaluated.values)
    return _Run(q, values, policy, factorization, iterations, converged)
