"""What one solve returns: ``Q*``, ``V*``, the optimal policies and their regions, and ``J``."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

from torch_mapirl.mdp import CenteredReward, PolicyValues, TabularMDP
from torch_mapirl.qstar._adjoint import Linearization
from torch_mapirl.qstar._region_cache import Region

__all__ = ["Solution"]


@dataclass(frozen=True)
class Solution:
    """``Q*``, ``V*``, policies and regions of a reward or a batch.

    What [`OptimalQ.solve`][torch_mapirl.qstar.OptimalQ.solve] returns.

    Attributes:
        mdp: The MDP solved.
        q: ``(*batch, S, A)`` optimal action values.
        values: ``(*batch, S)`` optimal state values.
        policies: ``(*batch, S)`` int64 optimal policies.
        regions: The optimality region (policy and factorization) of each batch element.
        state_only: Whether the rewards were ``(..., S)`` rather than ``(..., S, A)``.
        vmap_levels: The ``torch.func.vmap`` levels whose dims lead the batch, outermost first
            (see `torch_mapirl.qstar._adjoint.vmap_level`).
    """

    mdp: TabularMDP = field(repr=False)
    q: Tensor
    values: Tensor
    policies: Tensor
    regions: list[Region]
    state_only: bool
    vmap_levels: list = field(default_factory=list)

    def linearization(self, reward_dtype: torch.dtype | None = None) -> Linearization:
        """``J``, the linear map ``R ↦ (Q*, V*)`` inside these regions (its ``tangent`` and ``adjoint``).

        Args:
            reward_dtype: The rewards' dtype, in which gradients are returned (default: the MDP's).
        """
        return Linearization(
            mdp=self.mdp,
            policies=self.policies.reshape(-1, self.mdp.num_states),
            factorizations=[region.factorization for region in self.regions],
            batch=self.policies.shape[:-1],
            state_only=self.state_only,
            reward_dtype=self.mdp.dtype if reward_dtype is None else reward_dtype,
            # the list itself: the vmap rules of outer levels append to it after the solve
            vmap_levels=self.vmap_levels,
        )


@dataclass(frozen=True)
class Solved:
    """``Q*``, ``V*`` and the optimality region of one reward."""

    q: Tensor
    values: Tensor
    region: Region

    @classmethod
    def of(cls, centered: CenteredReward, evaluated: PolicyValues, region: Region) -> Solved:
        """The solution of the original reward from the values of its centred one."""
        return cls(centered.restore_values(evaluated.q), centered.restore_values(evaluated.values), region)
