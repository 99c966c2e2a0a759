"""Greedy policies of action values, with the deterministic tie-breaking every solver shares.

An action is *near-best* when ``q(s, a) ≥ max_b q(s, b) − δ`` with the tie threshold
``δ = max(rtol·(max q − min q), 16·eps·max|q|)`` over the whole table: differences below it are
rounding, not preference. The first term is relative to the *spread* of the values, so adding
a constant to the reward or scaling it by a positive factor changes no tie; the second is the
resolution of the values themselves (a large offset leaves fewer bits for the differences), so
rounding never breaks a tie. Keeping the current action on ties and otherwise
taking the lowest-index near-best action makes policy iteration unable to cycle, and makes two
solvers that agree to rounding return the same policy.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError
from torch_mapirl.mdp.checks import tie_tolerance

__all__ = ["near_best", "greedy_policy", "tie_threshold"]

# How many units of rounding of the largest value a difference must exceed to count.
_RESOLUTION_ULPS = 16


def tie_threshold(q: Tensor, rtol: float | None = None) -> Tensor:
    """The absolute tie threshold ``δ`` of each table of action values.

    Args:
        q: ``(..., S, A)`` action values.
        rtol: Tolerance relative to the values' spread;
            [`tie_tolerance`][torch_mapirl.mdp.checks.tie_tolerance] by default.

    Returns:
        ``(..., 1, 1)`` thresholds, broadcastable against ``q``.
    """
    rtol = tie_tolerance(q.dtype) if rtol is None else rtol
    q = q.detach()
    spread = q.amax(dim=(-2, -1), keepdim=True) - q.amin(dim=(-2, -1), keepdim=True)
    resolution = q.abs().amax(dim=(-2, -1), keepdim=True) * (_RESOLUTION_ULPS * torch.finfo(q.dtype).eps)
    return torch.maximum(spread * rtol, resolution)


def near_best(q: Tensor, rtol: float | None = None) -> Tensor:
    """The actions within the tie threshold ([`tie_threshold`][]) of each state's best.

    Args:
        q: ``(..., S, A)`` action values.
        rtol: Tolerance relative to the values' spread; the dtype's default when omitted.

    Returns:
        ``(..., S, A)`` boolean mask.
    """
    return q >= q.amax(-1, keepdim=True) - tie_threshold(q, rtol)


def greedy_policy(q: Tensor, *, current: Tensor | None = None, rtol: float | None = None) -> Tensor:
    """The greedy policy of ``q`` with deterministic tie-breaking.

    The current action is kept when it is near-best; otherwise the lowest-index near-best
    action is taken.

    Args:
        q: ``(..., S, A)`` action values.
        current: Optional ``(..., S)`` current policy to keep on ties.
        rtol: Tolerance relative to the values' spread; 1e-9 (float64) or 1e-4 (float32) by default.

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
