r"""Checked rewards and policies: validation once, the mid-range centring, the action-major layout.

Shape checks shared by the solvers, occupancy measures, likelihoods and metrics.

Solving with the reward's constant offset taken out, so that no policy depends on it.

Adding a constant ``c`` to every reward adds ``c/(1 − γ)`` to every value and changes no
policy's ranking (every transition row sums to one). Floating point does not share that
invariance: with ``c = 1e8`` and ``γ = 0.9`` the values are ≈ 1e9, their rounding alone is
≈ 1e-7, and any tolerance relative to ``|Q|`` grows a million-fold. The infinite-horizon
solvers therefore subtract the reward's mid-range ``c`` before solving and add ``c/(1 − γ)``
back to the values they return: the policies, the optimality-region test and every tie then
depend only on the reward's spread, and a positive scaling of the reward scales every
tolerance with it. Likelihoods take the offset out before they solve ([`split_offset`][]) and add its exact
effect back, so that not even the rounding of the returned values carries it.

The action-major column layout ``(S·A, b)`` in which whole Bellman sweeps are one product.

Row ``a·S + s`` of the MDP's transition matrix is ``P(· | s, a)``, so a batch of ``b`` rewards
laid out the same way lets one sparse matrix-matrix product back up every state, action and
reward at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl._arguments import as_tensor
from torch_mapirl._checking import validating
from torch_mapirl.errors import ArgumentError, MDPTypeError, NonFiniteError
from torch_mapirl.mdp._tabular import TabularMDP

__all__ = [
    "CheckedReward",
    "check_reward",
    "check_policy",
    "tie_rtol",
    "CenteredReward",
    "center_reward",
    "split_offset",
    "without_offset",
    "reward_columns",
]


# Tolerance for ties between actions and for the optimality-region test, relative to the
# spread of the action values (see mdp.greedy.tie_threshold): ~1e7 units of float64 rounding,
# far above what a solve of I − γT^π loses at γ = 0.99, far below any preference IRL can see.
_TIE_RTOL = {torch.float64: 1e-9, torch.float32: 1e-4}


def tie_rtol(dtype: torch.dtype) -> float:
    """Tolerance, relative to the spread of the action values, under which two count as tied."""
    return _TIE_RTOL[dtype]


@dataclass(frozen=True)
class CheckedReward:
    """A validated reward on the MDP's device and dtype, with the layout it was read as.

    Attributes:
        tensor: ``(*batch, S)`` (state-only) or ``(*batch, S, A)``.
        state_only: Whether the trailing axes are ``(S,)`` rather than ``(S, A)``.
        batch: The leading batch shape (``()`` for a single reward).
    """

    tensor: Tensor
    state_only: bool
    batch: torch.Size

    @property
    def tail(self) -> torch.Size:
        """The per-reward shape: ``(S,)`` or ``(S, A)``."""
        return self.tensor.shape[len(self.batch) :]

    def flat(self) -> Tensor:
        """The rewards stacked as ``(b, S)`` or ``(b, S, A)`` with ``b = prod(batch)``."""
        return self.tensor.reshape(-1, *self.tail)

    def unbatched(self) -> list[CheckedReward]:
        """One [`CheckedReward`][] per batch element, in row-major order."""
        return [CheckedReward(r, self.state_only, torch.Size()) for r in self.flat()]

    def state_action(self, num_actions: int) -> Tensor:
        """The reward as ``(*batch, S, A)`` (a broadcast view for a state-only reward)."""
        if not self.state_only:
            return self.tensor
        return self.tensor[..., None].expand(*self.tensor.shape, num_actions)


def check_reward(mdp, reward: Tensor, name: str = "reward") -> CheckedReward:
    """Validate a reward ``(..., S)`` or ``(..., S, A)`` and cast it to the MDP's dtype.

    A trailing ``(S, A)`` is always read as a state-action reward, so with ``S == A`` a batch
    of state rewards must have a leading batch dim of size != S or be passed one at a time.

    Args:
        mdp (TabularMDP): The MDP the reward belongs to.
        reward: The reward tensor.
        name: The argument's name, for messages.

    Returns:
        A [`CheckedReward`][] on the MDP's device and dtype.

    Raises:
        MDPTypeError: ``reward`` is not a floating tensor.
        ArgumentError: Its shape fits neither layout, it is an empty batch, or it is on the meta
            device (no values).
        NonFiniteError: An entry is NaN or infinite (the first one is named).
    """
    reward = as_tensor(reward)
    if not isinstance(reward, Tensor):
        raise MDPTypeError(f"{name} must be a torch.Tensor or NumPy array; got {type(reward).__name__}")
    if not reward.is_floating_point():
        raise MDPTypeError(f"{name} must be a floating tensor; got {reward.dtype}")
    if reward.device.type == "meta":
        raise ArgumentError(
            f"{name} is on the meta device and holds no values: materialize the reward model first "
            "(module.to_empty(device='cpu') and initialize its parameters)"
        )
    S, A = mdp.num_states, mdp.num_actions
    shape = tuple(reward.shape)
    reward = reward.to(device=mdp.device, dtype=mdp.dtype)
    if len(shape) >= 2 and shape[-2:] == (S, A):
        state_only = False
    elif len(shape) >= 1 and shape[-1] == S:
        state_only = True
    else:
        raise ArgumentError(f"{name} must have shape (..., {S}) or (..., {S}, {A}) for this MDP; got {shape}")
    batch = reward.shape[:-1] if state_only else reward.shape[:-2]
    if reward.numel() == 0:
        raise ArgumentError(f"{name} is an empty batch (shape {shape}): give at least one reward")
    if validating():  # the per-call value checks (torch_mapirl.validate_args)
        _check_values(mdp, reward, name)
    return CheckedReward(reward, state_only, batch)


def _check_values(mdp, reward: Tensor, name: str) -> None:
    """Refuse a NaN or infinite entry, and a reward whose values ``|R|/(1 − γ)`` would overflow the dtype.

    One reduction in the common case: ``max |R|`` is NaN or infinite exactly when an entry is.
    """
    if reward.numel() == 0:
        return
    magnitude = reward.detach().abs()
    largest = float(magnitude.max())
    if not math.isfinite(largest):
        bad = tuple(int(i) for i in (~torch.isfinite(reward.detach())).nonzero()[0])
        raise NonFiniteError(f"{name}{list(bad)} = {reward[bad].item()} is not finite")
    if not mdp.discount < 1.0:
        return
    # |V| ≤ max|R|/(1 − γ): past the dtype's largest value Q* is certainly inf (nearer, it is solved)
    limit = torch.finfo(reward.dtype).max * (1.0 - mdp.discount)
    if largest > limit:
        index = tuple(int(i) for i in (magnitude == largest).nonzero()[0])
        raise NonFiniteError(
            f"{name}{list(index)} = {reward.detach()[index].item():.6g}: values up to |R|/(1 − γ) = "
            f"{largest / (1.0 - mdp.discount):.3g} overflow {reward.dtype} (at most {limit:.3g} is safe at "
            f"γ = {mdp.discount}); rescale the reward"
        )


def check_policy(mdp, policy: Tensor, name: str = "policy") -> tuple[Tensor, bool]:
    """Validate a deterministic ``(..., S)`` or stochastic ``(..., S, A)`` policy.

    Args:
        mdp (TabularMDP): The MDP the policy acts in.
        policy: Integer actions ``(..., S)`` or probabilities ``(..., S, A)``.
        name: The argument's name, for messages.

    Returns:
        The policy (int64 actions, or probabilities in the MDP's dtype) and whether it is
        deterministic.

    Raises:
        MDPTypeError: ``policy`` is neither an integer nor a floating tensor.
        ArgumentError: Wrong shape, an action out of range, or rows that are not distributions.
    """
    policy = as_tensor(policy)
    if not isinstance(policy, Tensor):
        raise MDPTypeError(f"{name} must be a torch.Tensor or NumPy array; got {type(policy).__name__}")
    S, A = mdp.num_states, mdp.num_actions
    shape = tuple(policy.shape)
    if policy.dtype in (torch.int32, torch.int64, torch.int16, torch.int8, torch.uint8):
        if len(shape) < 1 or shape[-1] != S:
            raise ArgumentError(f"deterministic {name} must have shape (..., {S}); got {shape}")
        policy = policy.to(device=mdp.device, dtype=torch.int64)
        bad = ((policy < 0) | (policy >= A)).nonzero()
        if bad.shape[0]:
            index = tuple(int(i) for i in bad[0])
            raise ArgumentError(f"{name}{list(index)} = {int(policy[index])} is not an action in [0, {A})")
        return policy, True
    if not policy.is_floating_point():
        raise MDPTypeError(f"{name} must hold integer actions or float probabilities; got {policy.dtype}")
    if len(shape) < 2 or shape[-2:] != (S, A):
        raise ArgumentError(f"stochastic {name} must have shape (..., {S}, {A}); got {shape}")
    policy = policy.to(device=mdp.device, dtype=mdp.dtype)
    bad = (~torch.isfinite(policy) | (policy < 0)).nonzero()
    if bad.shape[0]:
        index = tuple(int(i) for i in bad[0])
        raise ArgumentError(f"{name}{list(index)} = {policy[index].item()} is not a probability")
    tolerance = 1e-8 if mdp.dtype == torch.float64 else 1e-4
    bad = ((policy.sum(-1) - 1).abs() > tolerance).nonzero()
    if bad.shape[0]:
        index = tuple(int(i) for i in bad[0])
        where = ", ".join(str(i) for i in index)
        raise ArgumentError(
            f"{name}[{where}, :] sums to {policy.sum(-1)[index].item():.10g}, expected 1 (tolerance {tolerance:g})"
        )
    return policy, False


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


def reward_columns(mdp: TabularMDP, reward: CheckedReward) -> Tensor:
    """A reward batch as action-major columns.

    Args:
        mdp: The MDP.
        reward: A checked reward ``(*batch, S)`` or ``(*batch, S, A)``.

    Returns:
        ``(S·A, b)`` contiguous, row ``a·S + s`` holding ``R(s, a)`` of every batch element.
    """
    S, A = mdp.num_states, mdp.num_actions
    sa = reward.state_action(A).reshape(-1, S, A)
    return sa.permute(2, 1, 0).reshape(A * S, -1).contiguous()
