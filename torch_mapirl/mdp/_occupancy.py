r"""Discounted occupancy (visitation) measures of a policy (docs/math.md, Bellman equations and policy evaluation).

``d^π = (I − γ(T^π)ᵀ)^{-1} α`` over states and ``ρ^π(s, a) = d^π(s) π(a|s)`` over state-action
pairs, so that ``V^π(α) = Σ ρ^π R`` and ``Σ ρ^π = 1/(1−γ)``. The infinite-horizon measure is one
transposed solve with the factorization of ``I − γT^π`` (which callers may pass in to reuse);
the finite-horizon measure ``Σ_{t<H} γ^t D_t`` runs the forward pass, also for time-varying
policies (docs/math.md, MaxEnt f_E).
"""

from __future__ import annotations

import torch
from torch import Tensor

from torch_mapirl._arguments import check_int
from torch_mapirl.errors import ArgumentError
from torch_mapirl.mdp._checks import check_policy
from torch_mapirl.mdp._linalg import Factorization
from torch_mapirl.mdp._policies import factorize_policy
from torch_mapirl.mdp._tabular import TabularMDP
from torch_mapirl.mdp._validation import check_initial

__all__ = ["state_occupancy", "state_action_occupancy"]


def state_occupancy(
    mdp: TabularMDP,
    policy: Tensor,
    *,
    initial: Tensor | None = None,
    horizon: int | None = None,
    factorization: Factorization | None = None,
    backend: str = "auto",
) -> Tensor:
    r"""Discounted state occupancy ``d^π(s) = Σ_t γ^t P(s_t = s)`` with ``s_0 ∼ α``.

    Args:
        mdp: The MDP.
        policy: Deterministic ``(S,)`` or stochastic ``(S, A)``; with a finite horizon also a
            time-varying ``(H, S)`` or ``(H, S, A)``.
        initial: Start distribution; the MDP's ``initial`` by default.
        horizon: ``None`` for the infinite horizon, else the number of steps ``H``.
        factorization: A factorization of ``I − γT^π`` to reuse (infinite horizon only).
        backend: Linear-solve backend when no factorization is given.

    Returns:
        ``(S,)`` occupancy summing to ``1/(1−γ)`` (or ``(1−γ^H)/(1−γ)`` for horizon H).
    """
    start = _start(mdp, initial)
    if horizon is None:
        policy, _ = check_policy(mdp, policy)
        if factorization is None:
            factorization = factorize_policy(mdp, policy, backend, validate=False)
        return factorization.solve(start, transpose=True)
    return _finite_occupancy(mdp, policy, start, horizon).sum(-1)


def state_action_occupancy(
    mdp: TabularMDP,
    policy: Tensor,
    *,
    initial: Tensor | None = None,
    horizon: int | None = None,
    factorization: Factorization | None = None,
    backend: str = "auto",
) -> Tensor:
    r"""Discounted state-action occupancy ``ρ^π(s, a) = Σ_t γ^t P(s_t = s, a_t = a)``.

    Arguments as [`state_occupancy`][].

    Returns:
        ``(S, A)`` occupancy; for a deterministic stationary π it is ``d^π(s)·1[a = π(s)]``.
    """
    start = _start(mdp, initial)
    if horizon is None:
        policy, deterministic = check_policy(mdp, policy)
        if factorization is None:
            factorization = factorize_policy(mdp, policy, backend, validate=False)
        d = factorization.solve(start, transpose=True)
        return d[:, None] * _as_probabilities(mdp, policy, deterministic)
    return _finite_occupancy(mdp, policy, start, horizon)


def _start(mdp: TabularMDP, initial: Tensor | None) -> Tensor:
    return mdp.initial if initial is None else check_initial(initial, mdp.num_states, mdp.dtype, mdp.device)


def _as_probabilities(mdp: TabularMDP, policy: Tensor, deterministic: bool) -> Tensor:
    if not deterministic:
        return policy
    return torch.nn.functional.one_hot(policy, mdp.num_actions).to(mdp.dtype)


def _finite_occupancy(mdp: TabularMDP, policy: Tensor, start: Tensor, horizon: int, *, validate: bool = True) -> Tensor:
    """``Σ_{t<H} γ^t D_{sa,t}`` with ``D_{sa,t} = π_t ⊙ D_t`` and ``D_{t+1} = Tᵀ D_{sa,t}``.

    Runs in the action-major layout of the transition matrix, so each step is one product
    with ``Tᵀ`` and no transposes. ``validate=False`` skips the policy check for callers whose
    policies are valid by construction (softmax policies of the MaxEnt forward pass).
    """
    check_int(horizon, "horizon", allow_none=True)
    S, A = mdp.num_states, mdp.num_actions
    time_varying = (policy.dim() == 2 and policy.dtype in (torch.int32, torch.int64)) or policy.dim() == 3
    if time_varying and policy.shape[0] != horizon:
        raise ArgumentError(
            f"a time-varying policy must have {horizon} steps to match horizon; got shape {tuple(policy.shape)}"
        )
    if validate:
        policy, deterministic = check_policy(mdp, policy)
    else:
        deterministic = policy.dtype in (torch.int32, torch.int64)
    probabilities = _as_probabilities(mdp, policy, deterministic).transpose(-1, -2)  # (.., A, S)
    if time_varying:
        columns = probabilities[..., None]
    else:
        columns = probabilities[None, :, :, None].expand(horizon, A, S, 1)
    return forward_visitation(mdp, columns, start[:, None], horizon)[..., 0].t()


def forward_visitation(mdp: TabularMDP, policy_columns: Tensor, start: Tensor, horizon: int) -> Tensor:
    """``Σ_{t<H} γ^t D_{sa,t}`` for time-varying policies in the action-major column layout.

    Args:
        mdp: The MDP.
        policy_columns: ``(H, A, S, b)`` probabilities ``π_t(a|s)`` for b policies.
        start: ``(S, b)`` start distributions.
        horizon: H.

    Returns:
        ``(A, S, b)`` discounted state-action visitations.
    """
    S, A = mdp.num_states, mdp.num_actions
    matrix_t = mdp.transition_matrix_t
    if start.shape[1] == 1:
        # one policy: D_t into preallocated rows, then one weighted reduction over t
        policy = policy_columns[..., 0]  # (H, A, S)
        distributions = torch.empty(horizon, S, dtype=mdp.dtype, device=mdp.device)
        distributions[0] = start[:, 0]
        for t in range(horizon - 1):
            torch.mv(matrix_t, (policy[t] * distributions[t]).reshape(A * S), out=distributions[t + 1])
        discounts = mdp.discount ** torch.arange(horizon, dtype=mdp.dtype, device=mdp.device)
        weighted = (discounts[:, None] * distributions)[:, None, :]
        return (policy * weighted).sum(0)[..., None]
    distribution = start
    total = torch.zeros(A, S, start.shape[1], dtype=mdp.dtype, device=mdp.device)
    weight = 1.0
    for t in range(horizon):
        joint = policy_columns[t] * distribution
        total.add_(joint, alpha=weight)
        if t + 1 < horizon:
            distribution = matrix_t @ joint.reshape(A * S, -1)
            weight *= mdp.discount
    return total
