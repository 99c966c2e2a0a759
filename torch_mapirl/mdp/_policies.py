r"""A fixed policy: its linear system ``I − γT^π``, its exact evaluation, and greedy policies with shared tie-breaking.

Policy evaluation: the values of a fixed policy, and action values from state values.

``V^π = (I − γT^π)^{-1} R^π`` by one linear solve per policy and
``Q(s, a) = R(s, a) + γ Σ_{s'} P(s'|s, a) V(s')`` (the paper's Eq. 1). These are the seam other
rooms use: policy iteration, the region test of [`OptimalQ`][torch_mapirl.OptimalQ] and the metrics
all evaluate through [`factored_policy_values`][], so a cached factorization gives bit-identical
values to the solver that made it.

The policy-evaluation system ``I − γT^π`` and its factorization.

Policy iteration, the adjoint of Theorem 3 and the occupancy measure all solve with
``I − γT^π``. For sparse MDPs on the CPU this module reuses one fill-reducing ordering across
policies whenever the pattern of a single policy's system is (nearly) the pattern of all
actions together — true of the gridworld, whose slip reaches every neighbour under every
action. The system is then gathered row by row from a pre-permuted copy of the MDP's system
rows, and SuperLU factors it in natural order; on the 24×24 gridworld this cuts the
factorization by ~30% and removes every per-policy permutation.

Greedy policies of action values, with the deterministic tie-breaking every solver shares.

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

from dataclasses import dataclass

import torch
from torch import Tensor

from torch_mapirl.errors import ArgumentError
from torch_mapirl.mdp import _csr as csr
from torch_mapirl.mdp._checks import CheckedReward, check_policy, check_reward, tie_rtol
from torch_mapirl.mdp._linalg import DenseLU, Factorization, SharedOrdering, SparseLU, factorize
from torch_mapirl.mdp._tabular import TabularMDP

__all__ = [
    "PolicyValues",
    "policy_reward",
    "q_of_checked",
    "q_from_values",
    "factored_policy_values",
    "policy_evaluation",
    "policy_system",
    "factorize_policy",
    "near_best",
    "greedy_policy",
    "tie_threshold",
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


def q_of_checked(mdp: TabularMDP, reward: CheckedReward, values: Tensor) -> Tensor:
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
    return q_of_checked(mdp, checked, values.to(device=mdp.device, dtype=mdp.dtype))


def factored_policy_values(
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
    return PolicyValues(q_of_checked(mdp, reward, values), values)


def policy_evaluation(mdp: TabularMDP, reward: Tensor, policy: Tensor, *, backend: str = "auto") -> Tensor:
    r"""Exact values ``V^π = (I − γT^π)^{-1} R^π`` by one linear solve per policy (Eq. 1).

    Args:
        mdp: The MDP.
        reward: ``(..., S)`` or ``(..., S, A)``.
        policy: Deterministic ``(..., S)`` int actions, or stochastic ``(..., S, A)``
            probabilities; batch dims broadcast against the reward's.
        backend: Linear-solve backend ([`factorize`][torch_mapirl.mdp.factorize]).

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


# Reuse the all-actions ordering when its pattern has at most this many times the non-zeros
# of one policy's system; beyond that the per-policy minimum-degree ordering is kept.
_SHARED_PATTERN_RATIO = 1.25
# A stochastic policy's system with more than S²/10 entries is built and factored dense.
_DENSE_FILL_DIVISOR = 10


def policy_system(mdp: TabularMDP, policy: Tensor, *, validate: bool = True) -> Tensor:
    r"""The matrix ``I − γT^π`` (dense, or CSR for a sparse MDP) of policy evaluation.

    Args:
        mdp: The MDP.
        policy: Deterministic ``(S,)`` or stochastic ``(S, A)`` policy.
        validate: Check ``policy`` first; solvers that validated it already pass ``False``
            (deterministic policies must then be int64 on the MDP's device).

    Returns:
        ``(S, S)`` dense or CSR matrix.
    """
    if validate:
        policy, _ = check_policy(mdp, policy)
    return _policy_system(mdp, policy)


def _policy_system(mdp: TabularMDP, policy: Tensor) -> Tensor:
    S, gamma = mdp.num_states, mdp.discount
    if not mdp.is_sparse:
        system = mdp.policy_matrix(policy).mul_(-gamma)
        system.diagonal().add_(1.0)
        return system
    if policy.dtype == torch.int64:
        return csr.gather_rows_csr(mdp.system_rows, policy * S + torch.arange(S, device=mdp.device))
    rows, cols, vals = mdp.policy_entries(policy)
    diagonal = torch.arange(S, device=mdp.device)
    return csr.csr_from_coo(
        torch.cat([rows, diagonal]),
        torch.cat([cols, diagonal]),
        torch.cat([vals * -gamma, torch.ones(S, dtype=mdp.dtype, device=mdp.device)]),
        (S, S),
    )


def factorize_policy(mdp: TabularMDP, policy: Tensor, backend: str = "auto", *, validate: bool = True) -> Factorization:
    r"""Factor ``I − γT^π`` for exact evaluation and adjoint solves.

    Args:
        mdp: The MDP.
        policy: Deterministic ``(S,)`` or stochastic ``(S, A)`` policy.
        backend: See [`torch_mapirl.mdp.factorize`][].
        validate: Check ``policy`` first; solvers that validated it already pass ``False``
            (deterministic policies must then be int64 on the MDP's device).

    Returns:
        A [`Factorization`][torch_mapirl.mdp.Factorization] that can be cached and reused.
    """
    mdp.require_discounted("factorize_policy (I − γT^π is singular at γ = 1)")
    if validate:
        policy, _ = check_policy(mdp, policy)
    if not mdp.is_sparse:
        system = _policy_system(mdp, policy)
        return DenseLU(system) if backend in ("auto", "dense") else factorize(system, backend)
    if policy.dtype != torch.int64 and backend in ("auto", "dense"):
        dense = _dense_stochastic_system(mdp, policy, force=backend == "dense")
        if dense is not None:
            return DenseLU(dense)
    on_cpu_lu = backend == "sparse_lu" or (backend == "auto" and mdp.device.type == "cpu")
    if on_cpu_lu and policy.dtype == torch.int64:
        ordering = shared_ordering(mdp)
        if ordering is not None:
            return ordering.factorize(policy.numpy())
    return factorize(_policy_system(mdp, policy), backend)


def _dense_stochastic_system(mdp: TabularMDP, policy: Tensor, *, force: bool) -> Tensor | None:
    r"""``I − γT^π`` of a stochastic policy on a sparse MDP as a dense matrix, when that is the cheaper form.

    Mixing every action's rows makes ``T^π`` far denser than ``T``: when its entries reach a
    tenth of ``S²`` (``force``: always) it is accumulated straight into a dense matrix, which
    skips the sort of a CSR build and lets a dense LU (faster than SuperLU at that fill) factor it.
    """
    S = mdp.num_states
    rows, cols, values = mdp.policy_entries(policy)
    if not force and rows.numel() * _DENSE_FILL_DIVISOR < S * S:
        return None
    system = torch.zeros(S, S, dtype=mdp.dtype, device=mdp.device)
    system.index_put_((rows, cols), values * -mdp.discount, accumulate=True)
    system.diagonal().add_(1.0)
    return system


def shared_ordering(mdp: TabularMDP) -> SharedOrdering | None:
    """The reusable ordering of a sparse MDP, computed once and kept on the MDP.

    Returns:
        The [`SharedOrdering`][torch_mapirl.mdp.SharedOrdering], or ``None`` when policies' patterns
        differ too much for one ordering to serve them all.
    """
    if mdp._shared_ordering_known:
        return mdp._shared_ordering
    S, A = mdp.num_states, mdp.num_actions
    uniform = torch.full((S, A), 1.0 / A, dtype=mdp.dtype, device=mdp.device)
    union = _policy_system(mdp, uniform)  # pattern of all actions together
    single = _policy_system(mdp, torch.zeros(S, dtype=torch.int64, device=mdp.device))
    plan = None
    if union.values().numel() <= _SHARED_PATTERN_RATIO * single.values().numel():
        permutation = torch.from_numpy(SparseLU(union).column_permutation.copy()).to(torch.int64)
        order = torch.argsort(permutation)
        position = torch.argsort(order)
        # Row a·S + i of the permuted rows is system row a·S + order[i], columns relabelled.
        source = csr.gather_rows_csr(mdp.system_rows, (torch.arange(A)[:, None] * S + order).reshape(-1))
        permuted = csr.csr_from_coo(
            csr.row_indices(source),
            position[source.col_indices().to(torch.int64)],
            source.values(),
            (A * S, S),
        )
        plan = SharedOrdering(permuted, order, position)
    mdp._shared_ordering, mdp._shared_ordering_known = plan, True
    return plan


# How many units of rounding of the largest value a difference must exceed to count.
_RESOLUTION_ULPS = 16


def tie_threshold(q: Tensor, rtol: float | None = None) -> Tensor:
    """The absolute tie threshold ``δ`` of each table of action values.

    Args:
        q: ``(..., S, A)`` action values.
        rtol: Tolerance relative to the values' spread;
            `tie_rtol` by default.

    Returns:
        ``(..., 1, 1)`` thresholds, broadcastable against ``q``.
    """
    rtol = tie_rtol(q.dtype) if rtol is None else rtol
    q = q.detach()
    spread = q.amax(dim=(-2, -1), keepdim=True) - q.amin(dim=(-2, -1), keepdim=True)
    resolution = q.abs().amax(dim=(-2, -1), keepdim=True) * (_RESOLUTION_ULPS * torch.finfo(q.dtype).eps)
    return torch.maximum(spread * rtol, resolution)


def tie_threshold_float(q: Tensor) -> float:
    """[`tie_threshold`][] of one ``(S, A)`` table as a float, with one reduction for float64.

    The region cache tests every scanned region against it; the spread and the largest
    magnitude both follow from the table's min and max, so one ``aminmax`` replaces four
    reductions, and float64 arithmetic in Python gives the same bits as torch's.
    """
    if q.dtype != torch.float64:
        return float(tie_threshold(q))
    low, high = (float(v) for v in torch.aminmax(q.detach()))
    resolution = max(abs(low), abs(high)) * (_RESOLUTION_ULPS * torch.finfo(torch.float64).eps)
    return max((high - low) * tie_rtol(torch.float64), resolution)


def near_best(q: Tensor, rtol: float | None = None) -> Tensor:
    """The actions within the tie threshold ([`tie_threshold`][]) of each state's best.

    Args:
        q: ``(..., S, A)`` action values.
        rtol: Tolerance relative to the values' spread; the dtype's default when omitted.

    Returns:
        ``(..., S, A)`` boolean mask.
    """
    if rtol is None and q.dim() == 2:  # one table, the solvers' case: the threshold as a float
        return q >= q.amax(-1, keepdim=True) - tie_threshold_float(q)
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
