"""Greedy policies of action values, with the deterministic tie-breaking every solver shares.

An action is *near-best* when ``q(s, a) ≥ max_b q(s, b) − rtol·max(1, max|q|)``: differences
below that are rounding, not preference. Keeping the current action on ties and otherwise
taking the lowest-index near-best action makes policy iteration unable to cycle, and makes two
solvers that agree to rounding return the same policy.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError
from torch_mapirl.mdp.checks import tie_tolerance

__all__ = ["near_best", "greedy_policy"]


def near_best(q: Tensor, rtol: float | None = None) -> Tensor:
    """The actions within ``rtol·max(1, max|q|)`` of each state's best.

    Args:
        q: ``(..., S, A)`` action values.
        rtol: Relative tie tolerance; :func:`~torch_mapirl.mdp.checks.tie_tolerance` by default.

    Returns:
        ``(..., S, A)`` boolean mask.
    """
    rtol = tie_tolerance(q.dtype) if rtol is None else rtol
    scale = q.detach().abs().amax(dim=(-2, -1), keepdim=True).clamp_min(1.0)
    return q >= q.amax(-1, keepdim=True) - rtol * scale


def greedy_policy(q: Tensor, *, current: Tensor | None = None, rtol: float | None = None) -> Tensor:
    """The greedy policy of ``q`` with deterministic tie-breaking.

    The current action is kept when it is near-best; otherwise the lowest-index near-best
    action is taken.

    Args:
        q: ``(..., S, A)`` action values.
        current: Optional ``(..., S)`` current policy to keep on ties.
        rtol: Relative tie tolerance; defaults to 1e-9 (float64) or 1e-4 (float32).

    Returns:
        ``(..., S)`` int64 actions.

    Raises:
        ArgumentError: ``q`` has fewer than two dimensions.
    """
    if q.dim() < 2:
        raise ArgumentError(f"q must have shape (..., S, A); got {tuple(q.shape)}")
    near = near_best(q, rtol)
    policy = near.to(torch.uint8).argmax(-1)
    if current is not None:
        keep = near.gather(-1, current[..., None].to(torch.int64)).squeeze(-1)
        policy = torch.where(keep, current.to(torch.int64), policy)
    return policy
