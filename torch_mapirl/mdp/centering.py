r"""Solving with the reward's constant offset taken out, so that no policy depends on it.

Adding a constant ``c`` to every reward adds ``c/(1 − γ)`` to every value and changes no
policy's ranking (every transition row sums to one). Floating point does not share that
invariance: with ``c = 1e8`` and ``γ = 0.9`` the values are ≈ 1e9, their rounding alone is
≈ 1e-7, and any tolerance relative to ``|Q|`` grows a million-fold. The infinite-horizon
solvers therefore subtract the reward's mid-range ``c`` before solving and add ``c/(1 − γ)``
back to the values they return: the policies, the optimality-region test and every tie then
depend only on the reward's spread, and a positive scaling of the reward scales every
tolerance with it. Likelihoods take the offset out before they solve ([`split_offset`][]) and add its exact
effect back, so that not even the rounding of the returned values carries it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl.mdp.checks import CheckedReward
from torch_mapirl.mdp.tabular import TabularMDP

__all__ = ["CenteredReward", "center_reward", "split_offset", "without_offset"]


@dataclass(frozen=True)
class CenteredReward:
    """A reward with its mid-range taken out, and the value offset that puts it back.

    Attributes:
        reward: The centred reward ``r − c`` (same layout and batch as the input).
        value_offset: ``(*batch)`` offsets ``c/(1 − γ)`` of the values.
    """

    reward: CheckedReward
    value_offset: Tensor

    def restore_values(self, values: Tensor) -> Tensor:
        """``(*batch, [H,] S)`` values of the original reward from those of the centred one."""
        offset = self.value_offset.reshape(*self.value_offset.shape, *([1] * (values.dim() - self.value_offset.dim())))
        return values + offset

    def scale(self) -> Tensor:
        """``(*batch)`` ``max |r − c|``: the reward's half-spread, the floor of every relative test."""
        dims = tuple(range(len(self.reward.batch), self.reward.tensor.dim()))
        return self.reward.tensor.abs().amax(dim=dims)


def center_reward(reward: CheckedReward, discount: float) -> CenteredReward:
    """Subtract each batch element's mid-range ``c = (max r + min r)/2``.

    Args:
        reward: A checked reward ``(*batch, S)`` or ``(*batch, S, A)``.
        discount: γ < 1 of the problem the values belong to.

    Returns:
        The [`CenteredReward`][]; ``value_offset = c/(1 − γ)``.
    """
    tensor = reward.tensor
    offset = _mid_range(tensor, tuple(range(len(reward.batch), tensor.dim())))
    centred = CheckedReward(tensor - offset, reward.state_only, reward.batch)
    return CenteredReward(centred, offset.reshape(reward.batch) / (1.0 - discount))


def split_offset(mdp: TabularMDP, reward: Tensor) -> tuple[Tensor, Tensor]:
    """``reward`` as its centred part plus each batch element's mid-range ``c`` (no gradient).

    A likelihood invariant to a constant shift evaluates the centred part alone; one that
    changes linearly with it (``f(r + c) = f(r) + k·c``) adds ``k·c`` back exactly. Taking
    ``c`` as a constant changes neither the value nor the gradient, and it keeps a large
    offset out of every value computed on the way. Only shape-based layout detection and
    reductions are used, so this runs under ``torch.func`` transforms.

    Args:
        mdp: The MDP, for the layout ``(..., S)`` or ``(..., S, A)``.
        reward: The reward, possibly requiring grad.

    Returns:
        The centred reward (like ``reward``) and the ``(...)`` batch of offsets ``c``.
    """
    state_action = reward.dim() >= 2 and tuple(reward.shape[-2:]) == (mdp.num_states, mdp.num_actions)
    dims = (-2, -1) if state_action else (-1,)
    offset = _mid_range(reward.detach(), dims)
    # a NaN or infinite entry is left for the solver's check to name, not turned into NaNs here
    offset = torch.where(torch.isfinite(offset), offset, torch.zeros_like(offset))
    return reward - offset, offset.reshape(reward.shape[: reward.dim() - len(dims)])


def _mid_range(tensor: Tensor, dims: tuple[int, ...]) -> Tensor:
    """``(max + min)/2`` over ``dims``, kept as size-1 dims (halves first: the sum could overflow)."""
    return tensor.amax(dim=dims, keepdim=True) / 2 + tensor.amin(dim=dims, keepdim=True) / 2


def without_offset(mdp: TabularMDP, reward: Tensor) -> Tensor:
    """The centred part of [`split_offset`][], for functions a constant shift leaves unchanged.

    Args:
        mdp: The MDP, for the layout.
        reward: The reward, possibly requiring grad.

    Returns:
        A tensor like ``reward``.
    """
    return split_offset(mdp, reward)[0]
