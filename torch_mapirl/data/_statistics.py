r"""Empirical statistics of expert demonstrations.

For M trajectories with steps ``h = 1..H_m``:

* counts ``n(s, a) = Σ_m Σ_h 1[(s_h^m, a_h^m) = (s, a)]``: every step counts, the last one of
  each trajectory included;
* empirical policy ``π̂_E(s, a) = n(s, a) / Σ_b n(s, b)``, 0 at unvisited states;
* visitation ``μ̂_E(s) = Σ_a n(s, a) / Σ_m H_m`` (= MH for equal lengths);
* discounted occupancy ``ρ̂_E(s, a) = (1/M) Σ_m Σ_h γ^{h−1} 1[...]``, so that the expert's
  empirical value of a reward is ``V̂^E(R) = Σ ρ̂_E R``;
* feature expectations ``Φᵀ ρ̂_E`` (the authors' ``featExp``).

Every function checks the demonstrations' indices against the MDP first and returns tensors in
the MDP's dtype, on its device.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor

from torch_mapirl.mdp import TabularMDP

if TYPE_CHECKING:
    from torch_mapirl.data._types import Demonstrations

__all__ = ["counts", "empirical_policy", "visitation", "occupancy", "feature_expectations"]


def counts(demonstrations: Demonstrations, mdp: TabularMDP) -> Tensor:
    """``n(s, a)``: visit counts of every state-action pair.

    Args:
        demonstrations: The expert data.
        mdp: The MDP (range check, dtype and device).

    Returns:
        ``(S, A)`` counts in the MDP's dtype.

    Raises:
        DemonstrationError: A state or action index is outside the MDP's range.
    """
    demonstrations.check_mdp(mdp)
    S, A = mdp.num_states, mdp.num_actions
    return torch.bincount(_flat_pairs(demonstrations, mdp), minlength=S * A).view(S, A).to(mdp.dtype)


def empirical_policy(demonstrations: Demonstrations, mdp: TabularMDP) -> Tensor:
    """``π̂_E``: action frequencies per state, all-zero rows at unvisited states.

    Args:
        demonstrations: The expert data.
        mdp: The MDP (range check, dtype and device).

    Returns:
        ``(S, A)`` frequencies in the MDP's dtype.

    Raises:
        DemonstrationError: A state or action index is outside the MDP's range.
    """
    pair_counts = counts(demonstrations, mdp)
    visits = pair_counts.sum(1, keepdim=True)
    return torch.where(visits > 0, pair_counts / visits.clamp_min(1), torch.zeros_like(pair_counts))


def visitation(demonstrations: Demonstrations, mdp: TabularMDP) -> Tensor:
    """``μ̂_E``: fraction of all steps spent in each state.

    Args:
        demonstrations: The expert data.
        mdp: The MDP (range check, dtype and device).

    Returns:
        ``(S,)`` fractions in the MDP's dtype, summing to 1.

    Raises:
        DemonstrationError: A state or action index is outside the MDP's range.
    """
    return counts(demonstrations, mdp).sum(1) / demonstrations.total_steps


def occupancy(demonstrations: Demonstrations, mdp: TabularMDP, discount: float | None = None) -> Tensor:
    """``ρ̂_E``: discounted empirical state-action occupancy, normalized by M.

    Args:
        demonstrations: The expert data.
        mdp: The MDP (range check, dtype, device, and γ unless ``discount`` is given).
        discount: Override of γ (1.0 gives counts / M).

    Returns:
        ``(S, A)`` occupancy in the MDP's dtype.

    Raises:
        DemonstrationError: A state or action index is outside the MDP's range.
    """
    demonstrations.check_mdp(mdp)
    gamma = mdp.discount if discount is None else float(discount)
    S, A = mdp.num_states, mdp.num_actions
    steps = torch.arange(demonstrations.states.shape[1], device=mdp.device, dtype=mdp.dtype)
    weights = (gamma**steps).expand(demonstrations.num_trajectories, -1)[demonstrations.mask.to(mdp.device)]
    total = torch.zeros(S * A, dtype=mdp.dtype, device=mdp.device)
    total.index_add_(0, _flat_pairs(demonstrations, mdp), weights)
    return total.view(S, A) / demonstrations.num_trajectories


def feature_expectations(demonstrations: Demonstrations, mdp: TabularMDP, discount: float | None = None) -> Tensor:
    """``Φᵀ ρ̂_E``: discounted empirical feature expectations.

    Args:
        demonstrations: The expert data.
        mdp: The MDP, with features (range check, dtype, device, and γ unless ``discount`` is given).
        discount: Override of γ.

    Returns:
        ``(K,)`` feature expectations in the MDP's dtype.

    Raises:
        DemonstrationError: A state or action index is outside the MDP's range.
        MDPValidationError: The MDP has no features.
    """
    return mdp.feature_expectations(occupancy(demonstrations, mdp, discount))


def _flat_pairs(demonstrations: Demonstrations, mdp: TabularMDP) -> Tensor:
    """The flat index ``s·A + a`` of every real (unpadded) step, on the MDP's device."""
    flat = demonstrations.states * mdp.num_actions + demonstrations.actions
    return flat[demonstrations.mask].to(mdp.device)
