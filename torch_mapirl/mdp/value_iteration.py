r"""Value iteration ``V ← max_a (R_a + γ T_a V)``, batched over rewards.

Rewards are laid out as action-major columns ([`torch_mapirl.mdp.columns`][]) so that one
sparse matrix-matrix product backs up a whole batch per sweep.
"""

from __future__ import annotations

import warnings

import torch
from torch import Tensor

from torch_mapirl.arguments import check_int, check_tolerance
from torch_mapirl.errors import ConvergenceWarning
from torch_mapirl.mdp.centering import center_reward
from torch_mapirl.mdp.checks import check_reward
from torch_mapirl.mdp.columns import reward_columns
from torch_mapirl.mdp.evaluation import q_values
from torch_mapirl.mdp.greedy import greedy_policy
from torch_mapirl.mdp.results import SolveResult
from torch_mapirl.mdp.tabular import TabularMDP

__all__ = ["value_iteration", "SWEEP_RTOL"]

#: Default convergence tolerance of value sweeps relative to ``max(‖V − c/(1−γ)‖∞, ‖R − c‖∞)``
#: (the values and reward without the reward's mid-range ``c``, `torch_mapirl.mdp.centering`):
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
    q = q_values(mdp, centered.reward, values)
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
