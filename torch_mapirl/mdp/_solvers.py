r"""The exact solvers of the Bellman optimality equations: value iteration and policy iteration, and their results.

The result objects of the exact and the soft solvers.

Value iteration ``V ← max_a (R_a + γ T_a V)``, batched over rewards.

Rewards are laid out as action-major columns (`_checks`) so that one
sparse matrix-matrix product backs up a whole batch per sweep.

Howard's policy iteration with exact evaluation and warm starts.

The recommended solver at γ = 0.99: each step evaluates the policy exactly with one
factorization of ``I − γT^π`` (`_linalg`) and improves it greedily with
the deterministic tie-breaking of `_policies`, so it cannot cycle. The
factorization of the final policy is returned: it is what the region cache of
[`OptimalQ`][torch_mapirl.OptimalQ] stores and what the adjoint gradient solves with.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import torch
from torch import Tensor

from torch_mapirl._arguments import check_int, check_tolerance
from torch_mapirl.errors import ArgumentError, ConvergenceWarning
from torch_mapirl.mdp._checks import (
    CenteredReward,
    CheckedReward,
    center_reward,
    check_policy,
    check_reward,
    reward_columns,
)
from torch_mapirl.mdp._linalg import Factorization
from torch_mapirl.mdp._loops import policy_loop
from torch_mapirl.mdp._policies import (
    PolicyValues,
    greedy_policy,
    q_of_checked,
)
from torch_mapirl.mdp._tabular import TabularMDP

__all__ = ["SolveResult", "SoftSolveResult", "value_iteration", "SWEEP_RTOL", "policy_iteration", "improve_policy"]


@dataclass(frozen=True)
class SolveResult:
    """Optimal (or evaluated) values of an MDP under one reward or a batch of rewards.

    Attributes:
        q: ``(..., S, A)`` action values.
        values: ``(..., S)`` state values.
        policy: ``(..., S)`` int64 greedy policy with deterministic tie-breaking.
        iterations: Sweeps (value iteration) or improvement steps (policy iteration); the
            maximum over the batch.
        converged: Whether every batch element met its stopping rule.
        factorizations: For policy iteration, the factorization of ``I − γT^π`` of the returned
            policy, one per batch element in row-major order; empty for value iteration.
    """

    q: Tensor
    values: Tensor
    policy: Tensor
    iterations: int
    converged: bool
    factorizations: tuple[Factorization, ...] = field(default=(), repr=False)

    @property
    def factorization(self) -> Factorization:
        """The single factorization of an unbatched policy-iteration result.

        Raises:
            ArgumentError: The result holds a batch, or none (value iteration).
        """
        if len(self.factorizations) != 1:
            raise ArgumentError(
                f"this result holds {len(self.factorizations)} factorizations; "
                "use .factorizations for a batch (value iteration keeps none)"
            )
        return self.factorizations[0]


@dataclass(frozen=True)
class SoftSolveResult:
    r"""Soft (maximum-entropy) values.

    For a finite horizon ``H`` a time axis is inserted before the state axis: ``q[..., t, :, :]``
    is ``Q_t`` for ``t = 0..H−1`` (with ``V_H = 0``). For the infinite horizon there is none.

    Attributes:
        q: ``(..., [H,] S, A)`` soft action values.
        values: ``(..., [H,] S)`` soft state values ``τ·logsumexp_a Q/τ``.
        log_policy: ``(..., [H,] S, A)`` log of the soft-optimal policy ``(Q − V)/τ``.
        iterations: Backward steps (finite), sweeps or Newton steps (infinite).
        converged: Whether the stopping rule was met (always true for a finite horizon).
    """

    q: Tensor
    values: Tensor
    log_policy: Tensor
    iterations: int
    converged: bool


#: Default convergence tolerance of value sweeps relative to ``max(‖V − c/(1−γ)‖∞, ‖R − c‖∞)``
#: (the values and reward without the reward's mid-range ``c``, `torch_mapirl.mdp._checks`):
#: 1e-12 in float64; float32 rounding alone is ~1e-7 relative, so it gets 1e-6.
SWEEP_RTOL = {torch.float64: 1e-12, torch.float32: 1e-6}

# The convergence test costs as much as a sweep at small sizes, so it runs every few sweeps;
# at most _CHECK_EVERY − 1 extra sweeps are done, each only tightening the result.
_CHECK_EVERY = 8


def value_iteration(
    mdp: TabularMDP,
    reward: Tensor,
    *,
    rtol: float | None = None,
    max_iterations: int = 10_000,
    initial_values: Tensor | None = None,
) -> SolveResult:
    r"""Value iteration ``V ← max_a (R_a + γ T_a V)``, batched over rewards.

    Starts from ``V₀ = max_a R`` (or ``initial_values``) and stops when the sup-norm change of
    a sweep falls below ``rtol·max(‖V‖∞, ‖R‖∞)`` for every batch element, both measured
    without the reward's mid-range (which is solved out, so a constant offset changes nothing).

    Args:
        mdp: The MDP.
        reward: ``(..., S)`` or ``(..., S, A)``.
        rtol: Relative stopping tolerance; 1e-12 (float64) or 1e-6 (float32) by default.
        max_iterations: Sweep cap (warns with [`ConvergenceWarning`][] when reached).
        initial_values: Optional ``(..., S)`` starting values.

    Returns:
        A [`SolveResult`][] (no factorizations).
    """
    mdp.require_discounted("value_iteration")
    checked = check_reward(mdp, reward)
    max_iterations = check_int(max_iterations, "max_iterations")
    S, A = mdp.num_states, mdp.num_actions
    rtol = SWEEP_RTOL[mdp.dtype] if rtol is None else check_tolerance(rtol, "rtol")
    centered = center_reward(checked, mdp.discount)
    columns = reward_columns(mdp, centered.reward)
    if initial_values is None:
        values = columns.view(A, S, -1).amax(0).contiguous()
    else:
        start = initial_values.to(mdp.device, mdp.dtype).expand(*checked.batch, S)
        values = (start - centered.value_offset[..., None]).reshape(-1, S).t().contiguous()
    floor = centered.scale().reshape(-1)
    values, iteration, converged = _sweep(mdp, columns, values, rtol * floor, rtol, max_iterations)
    if not converged:
        warnings.warn(
            f"value_iteration reached max_iterations={max_iterations} before rtol={rtol:g}",
            ConvergenceWarning,
            stacklevel=2,
        )
    values = values.t().reshape(*checked.batch, S)
    q = q_of_checked(mdp, centered.reward, values)
    policy = greedy_policy(q)
    return SolveResult(centered.restore_values(q), centered.restore_values(values), policy, iteration, converged)


def _sweep(mdp: TabularMDP, columns: Tensor, values: Tensor, floor: Tensor, rtol: float, max_iterations: int):
    """Bellman sweeps on column-stacked values ``(S, b)``; returns (values, sweeps, converged)."""
    matrix, gamma, A = mdp.transition_matrix, mdp.discount, mdp.num_actions
    S = values.shape[0]
    single = values.shape[1] == 1
    reward_vec = columns[:, 0].contiguous()
    current = values[:, 0].contiguous() if single else values
    for iteration in range(1, max_iterations + 1):
        if single:
            updated = torch.addmv(reward_vec, matrix, current, alpha=gamma).view(A, S).amax(0)
        else:
            updated = torch.addmm(columns, matrix, current, alpha=gamma).view(A, S, -1).amax(0)
        if iteration % _CHECK_EVERY == 0 or iteration == max_iterations:
            change = (updated - current).abs().amax(0)
            if bool((change <= torch.maximum(rtol * updated.abs().amax(0), floor)).all()):
                return (updated[:, None] if single else updated), iteration, True
        current = updated
    return (current[:, None] if single else current), max_iterations, False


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
        backend: Linear-solve backend ([`factorize`][torch_mapirl.mdp.factorize]).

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
    evaluated, policy, factorization, iterations, converged = improve_policy(
        mdp, centered, policy, backend, max_iterations
    )
    return _restored(centered, evaluated, policy, factorization, iterations, converged)


def improve_policy(
    mdp: TabularMDP, centered: CenteredReward, policy: Tensor, backend: str = "auto", max_iterations: int = 1000
) -> tuple[PolicyValues, Tensor, Factorization, int, bool]:
    """Howard's loop on one reward already checked and centred, from a trusted deterministic start.

    The seam for callers that have validated the reward once (``OptimalQ`` on a cache miss):
    nothing is checked or centred again.

    Args:
        mdp: The MDP.
        centered: One centred reward (``CenteredReward`` of an unbatched checked reward).
        policy: ``(S,)`` int64 start.
        backend: Linear-solve backend.
        max_iterations: Cap on improvement steps.

    Returns:
        ``(evaluated, policy, factorization, iterations, converged)``, the values those of the
        centred reward.
    """
    return policy_loop(mdp, backend).improve(centered.reward, policy, max_iterations)


def _restored(centered: CenteredReward, evaluated, policy, factorization, iterations: int, converged: bool) -> _Run:
    """The run's result with the reward's offset put back into the values."""
    q, values = centered.restore_values(evaluated.q), centered.restore_values(evaluated.values)
    return _Run(q, values, policy, factorization, iterations, converged)
